//! Network input: how an RGB image becomes the normalised `[3, H, W]` tensor data the detector expects, and the
//! map of viewing rays ([`ray_map`]) its heads see beside the features.

use ba2det_geom::PinholeCamera;
use burn::prelude::*;

use crate::ModelError;
use crate::config::OUTPUT_STRIDE;

/// Channels of the ray map ([`ray_map`]).
pub const RAY_CHANNELS: usize = 2;

/// The viewing ray of every stride-4 output cell of each image: `(u − cx) / fx` and `(v − cy) / fy` at the
/// cell centre (input pixel `4·x + 1.5`, `4·y + 1.5`), from the image's network-input camera.
///
/// # Shapes
/// - output `[cameras.len(), 2, height, width]` (`width`, `height`: the output map size)
pub fn ray_map(cameras: &[PinholeCamera], width: usize, height: usize, device: &Device) -> Tensor<4> {
    let plane = width * height;
    let mut values = vec![0.0f32; cameras.len() * RAY_CHANNELS * plane];
    let centre = |i: usize| (i * OUTPUT_STRIDE) as f64 + 0.5 * (OUTPUT_STRIDE as f64 - 1.0);
    for (c, camera) in cameras.iter().enumerate() {
        let k = &camera.intrinsics;
        let base = c * RAY_CHANNELS * plane;
        for y in 0..height {
            let ry = ((centre(y) - k.cy) / k.fy) as f32;
            for x in 0..width {
                values[base + y * width + x] = ((centre(x) - k.cx) / k.fx) as f32;
                values[base + plane + y * width + x] = ry;
            }
        }
    }
    Tensor::from_data(
        TensorData::new(values, [cameras.len(), RAY_CHANNELS, height, width]),
        device,
    )
}

/// Per-channel mean (RGB, 0–1 scale) subtracted from the input (ImageNet's).
pub const IMAGE_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// Per-channel standard deviation (RGB, 0–1 scale) the input is divided by (ImageNet's).
pub const IMAGE_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Normalised channel-major values of an interleaved RGB8 image already at the network input size.
///
/// # Errors
/// [`ModelError::Shape`] when `rgb` is not `width · height · 3` bytes.
pub fn normalized_chw(rgb: &[u8], width: usize, height: usize) -> Result<Vec<f32>, ModelError> {
    if rgb.len() != width * height * 3 {
        return Err(ModelError::Shape {
            what: "RGB8 image bytes",
            expected: format!("{width}x{height}x3 = {}", width * height * 3),
            got: rgb.len().to_string(),
        });
    }
    let plane = width * height;
    let mut out = vec![0.0f32; 3 * plane];
    for (i, px) in rgb.chunks_exact(3).enumerate() {
        for c in 0..3 {
            out[c * plane + i] = (px[c] as f32 / 255.0 - IMAGE_MEAN[c]) / IMAGE_STD[c];
        }
    }
    Ok(out)
}

/// Stacks normalised images (each from [`normalized_chw`]) into a batch tensor.
///
/// # Shapes
/// - output `[images.len(), 3, height, width]`
///
/// # Errors
/// [`ModelError::Shape`] when an image has the wrong number of values.
pub fn batch_tensor(
    images: &[Vec<f32>],
    width: usize,
    height: usize,
    device: &Device,
) -> Result<Tensor<4>, ModelError> {
    let mut values = Vec::with_capacity(images.len() * 3 * width * height);
    for img in images {
        if img.len() != 3 * width * height {
            return Err(ModelError::Shape {
                what: "normalised image values",
                expected: (3 * width * height).to_string(),
                got: img.len().to_string(),
            });
        }
        values.extend_from_slice(img);
    }
    Ok(Tensor::from_data(
        TensorData::new(values, [images.len(), 3, height, width]),
        device,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ba2det_geom::Intrinsics;
    use nalgebra::Point2;

    #[test]
    fn the_ray_map_holds_each_cells_viewing_ray_and_mirrors_with_the_camera() {
        let camera = PinholeCamera::new(
            Intrinsics {
                fx: 200.0,
                fy: 190.0,
                cx: 170.0,
                cy: 70.0,
            },
            384,
            128,
        );
        let (w, h) = (96, 32);
        let cameras = [camera, camera.flipped_horizontally()];
        let map: Vec<f32> = ray_map(&cameras, w, h, &Device::default())
            .into_data()
            .try_into_vec_as::<f32>()
            .unwrap();
        let at = |image: usize, channel: usize, x: usize, y: usize| {
            map[((image * RAY_CHANNELS + channel) * h + y) * w + x] as f64
        };
        for (x, y) in [(0, 0), (17, 5), (95, 31)] {
            // The cell centre's pixel, back-projected: the ray map is the normalised image coordinate.
            let pixel = Point2::new(4.0 * x as f64 + 1.5, 4.0 * y as f64 + 1.5);
            let ray = camera.ray(&pixel);
            assert!((at(0, 0, x, y) - ray.x / ray.z).abs() < 1e-5, "cell ({x}, {y})");
            assert!((at(0, 1, x, y) - ray.y / ray.z).abs() < 1e-5, "cell ({x}, {y})");
            // The mirrored camera sees the mirrored ray at the mirrored cell.
            assert!((at(1, 0, w - 1 - x, y) + at(0, 0, x, y)).abs() < 1e-5);
            assert!((at(1, 1, w - 1 - x, y) - at(0, 1, x, y)).abs() < 1e-5);
        }
    }
}
