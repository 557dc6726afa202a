//! Deterministic integer hashing and tileable value noise: the randomness of textures and sensor noise.
//!
//! Everything here is a pure function of its integer inputs (no global state, no thread order), so a texture or a
//! noise pattern is the same whichever thread computes it.

/// A 32-bit avalanche hash (Chris Wellons' `lowbias32`).
pub(crate) fn hash32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// Hash of a lattice point and a seed.
pub(crate) fn hash3(x: i32, y: i32, seed: u32) -> u32 {
    hash32(
        (x as u32).wrapping_mul(0x9e37_79b1)
            ^ hash32((y as u32).wrapping_add(seed.wrapping_mul(0x85eb_ca77))),
    )
}

/// A hash mapped to `[0, 1)`.
pub(crate) fn unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// Value noise in `[0, 1)` with lattice spacing `cell` texels, periodic with period `period` texels
/// (`period` a multiple of `cell`), so textures built from it tile seamlessly.
pub(crate) fn value_noise(x: f32, y: f32, cell: f32, period: i32, seed: u32) -> f32 {
    let cells = (period as f32 / cell).round().max(1.0) as i32;
    let (gx, gy) = (x / cell, y / cell);
    let (x0, y0) = (gx.floor(), gy.floor());
    let (fx, fy) = (smooth(gx - x0), smooth(gy - y0));
    let (ix, iy) = (x0 as i32, y0 as i32);
    let at = |i: i32, j: i32| unit(hash3(i.rem_euclid(cells), j.rem_euclid(cells), seed));
    let top = at(ix, iy) + (at(ix + 1, iy) - at(ix, iy)) * fx;
    let bottom = at(ix, iy + 1) + (at(ix + 1, iy + 1) - at(ix, iy + 1)) * fx;
    top + (bottom - top) * fy
}

/// Fractal (multi-octave) value noise in `[0, 1)`, starting at lattice spacing `cell` and halving it per octave.
pub(crate) fn fbm(x: f32, y: f32, cell: f32, octaves: u32, period: i32, seed: u32) -> f32 {
    let (mut sum, mut norm, mut amp, mut c) = (0.0, 0.0, 1.0, cell);
    for o in 0..octaves {
        sum += amp * value_noise(x, y, c.max(1.0), period, seed.wrapping_add(o * 7919));
        norm += amp;
        amp *= 0.5;
        c *= 0.5;
    }
    sum / norm
}

/// A symmetric, roughly Gaussian sample with unit standard deviation from a hash (sum of four uniforms).
pub(crate) fn gaussianish(h: u32) -> f32 {
    let a = (h & 0xff) as f32 + ((h >> 8) & 0xff) as f32 + ((h >> 16) & 0xff) as f32 + (h >> 24) as f32;
    // Sum of 4 uniforms on [0, 255]: mean 510, standard deviation 255·sqrt(4/12) ≈ 147.2.
    (a - 510.0) * (1.0 / 147.2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_noise_tiles_with_its_period() {
        for &(x, y) in &[(0.3f32, 7.9f32), (13.0, 2.5), (63.7, 63.2)] {
            let a = value_noise(x, y, 8.0, 64, 5);
            let b = value_noise(x + 64.0, y - 64.0, 8.0, 64, 5);
            assert!((a - b).abs() < 1e-5, "{a} vs {b} at ({x}, {y})");
            assert!((0.0..1.0).contains(&a));
        }
    }

    #[test]
    fn gaussianish_has_unit_spread() {
        let n = 20_000u32;
        let samples: Vec<f32> = (0..n).map(|i| gaussianish(hash32(i))).collect();
        let mean = samples.iter().sum::<f32>() / n as f32;
        let var = samples.iter().map(|s| (s - mean) * (s - mean)).sum::<f32>() / n as f32;
        assert!(
            mean.abs() < 0.03 && (var.sqrt() - 1.0).abs() < 0.05,
            "mean {mean}, sd {}",
            var.sqrt()
        );
    }
}
