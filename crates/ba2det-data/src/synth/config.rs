//! The generator's configuration.

use serde::{Deserialize, Serialize};

use super::SynthError;

/// KITTI-like intrinsics of the full-size image (the left colour camera of the KITTI tracking benchmark,
/// [`ba2det_geom::KITTI_INTRINSICS`]).
pub const KITTI_FOCAL: f64 = ba2det_geom::KITTI_INTRINSICS.fx;
/// Principal point u of the full-size image, pixels.
pub const KITTI_CX: f64 = ba2det_geom::KITTI_INTRINSICS.cx;
/// Principal point v of the full-size image, pixels.
pub const KITTI_CY: f64 = ba2det_geom::KITTI_INTRINSICS.cy;
/// Full-size image width, pixels.
pub const KITTI_WIDTH: u32 = ba2det_geom::KITTI_WIDTH;
/// Full-size image height, pixels.
pub const KITTI_HEIGHT: u32 = ba2det_geom::KITTI_HEIGHT;

/// Which street scene the generator builds: road layout, traffic and the ego car's speed profile.
///
/// Written in `synth.json` and TOML as `"urban"` or `"traffic_jam"` (`"traffic-jam"` is read as well); a
/// `synth.json` without the field is an urban dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneKind {
    /// A curving urban street driven at `min_speed`–`max_speed` (8–15 m/s by default): parked cars on both
    /// kerbs, oncoming and overtaking traffic at its own speeds, sometimes a leader ahead. The default.
    #[default]
    Urban,
    /// Dense stop-and-go traffic on the same street: bumper-to-bumper queues in all four lanes, vans and trucks
    /// beside and ahead of the ego car, the same-direction queues moving with the ego car (within ±2 m/s),
    /// the oncoming queues crawling (at most 3 m/s), some parked cars at the kerbs, and the ego car stopping and
    /// going between 0 and 8 m/s with at least one standstill. `min_speed`, `max_speed`, `traffic_gap`,
    /// `parked_density` and `stop_sequence`'s braking apply to the urban scene only (see the `synth` module
    /// docs for the figures).
    #[serde(alias = "traffic-jam")]
    TrafficJam,
}

impl std::fmt::Display for SceneKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Urban => "urban",
            Self::TrafficJam => "traffic_jam",
        })
    }
}

/// Everything that determines a synthetic dataset. The same config (seed included) gives byte-identical files.
///
/// Written as `synth.json` in the dataset root. Unknown fields are rejected so that typos do not pass silently.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthConfig {
    /// Seed of every random choice (scene layout, textures, traffic, sensor noise).
    pub seed: u64,
    /// The street scene (urban traffic, or a traffic jam).
    pub scene: SceneKind,
    /// Number of ordinary driving sequences.
    pub sequences: usize,
    /// Frames per sequence.
    pub frames: usize,
    /// Image scale: 1.0 is KITTI's 1242×375 with f ≈ 721 px; the intrinsics are scaled with the image.
    pub scale: f64,
    /// Frame rate, frames per second (KITTI: 10).
    pub fps: f64,
    /// Add one more sequence, after the ordinary ones, in which the ego car brakes to a standstill for about a
    /// third of the frames (no ego-motion: the degenerate case for structure-from-motion). In the traffic-jam
    /// scene, where every sequence stops and goes, the extra sequence is one more of those.
    pub stop_sequence: bool,
    /// Camera height above the road, metres (KITTI: 1.65).
    pub camera_height: f64,
    /// Lowest ego speed between stops, m/s (urban scene).
    pub min_speed: f64,
    /// Highest ego speed, m/s (urban scene).
    pub max_speed: f64,
    /// Largest road curvature, 1/m (1/90: curves of at least 90 m radius).
    pub max_curvature: f64,
    /// Fraction of the parking strips that hold parked vehicles, 0–1 (urban scene).
    pub parked_density: f64,
    /// Mean gap between moving vehicles in one lane, metres (smaller: denser traffic; urban scene).
    pub traffic_gap: f64,
    /// Farthest depth drawn, metres.
    pub view_distance: f64,
    /// Standard deviation of the sensor noise in 8-bit levels at mid-grey.
    pub noise_sigma: f64,
    /// Objects with fewer visible pixels than this are treated as hidden (no label in that frame); so are
    /// slivers one pixel wide or tall, whose box would have zero area.
    pub min_visible_pixels: u32,
}

impl Default for SynthConfig {
    /// One 100-frame sequence at KITTI resolution, seed 1, 8–15 m/s at 10 fps, busy urban street: the
    /// embedded default dataset. Tuned so that a sequence shows a few dozen distinct vehicles, a third of them
    /// moving, with KITTI-like sizes, occlusions and truncations.
    fn default() -> Self {
        Self {
            seed: 1,
            scene: SceneKind::Urban,
            sequences: 1,
            frames: 100,
            scale: 1.0,
            fps: 10.0,
            stop_sequence: false,
            camera_height: 1.65,
            min_speed: 8.0,
            max_speed: 15.0,
            max_curvature: 1.0 / 90.0,
            parked_density: 0.65,
            traffic_gap: 35.0,
            view_distance: 150.0,
            noise_sigma: 2.0,
            min_visible_pixels: 10,
        }
    }
}

impl SynthConfig {
    /// Total number of sequences (the ordinary ones plus the stop sequence, if any).
    pub fn total_sequences(&self) -> usize {
        self.sequences + usize::from(self.stop_sequence)
    }

    /// Whether sequence `index` is the stop sequence.
    pub fn is_stop_sequence(&self, index: usize) -> bool {
        self.stop_sequence && index == self.sequences
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`SynthError::InvalidConfig`] naming the first field out of range, with its value.
    pub fn validate(&self) -> Result<(), SynthError> {
        let bad = |field: &'static str, value: String, reason: &'static str| {
            Err(SynthError::InvalidConfig { field, value, reason })
        };
        if self.total_sequences() == 0 {
            return bad(
                "sequences",
                self.sequences.to_string(),
                "at least one sequence is needed",
            );
        }
        if self.total_sequences() > 10_000 {
            return bad(
                "sequences",
                self.sequences.to_string(),
                "sequence names have four digits",
            );
        }
        if self.frames == 0 || self.frames > 1_000_000 {
            return bad("frames", self.frames.to_string(), "must be in 1..=1000000");
        }
        if !(self.scale.is_finite() && self.scale > 0.0 && self.scale <= 4.0) {
            return bad("scale", self.scale.to_string(), "must be in (0, 4]");
        }
        if (KITTI_HEIGHT as f64 * self.scale).round() < 8.0 {
            return bad(
                "scale",
                self.scale.to_string(),
                "the image would be less than 8 pixels high",
            );
        }
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return bad("fps", self.fps.to_string(), "must be positive");
        }
        if !(self.camera_height.is_finite() && self.camera_height > 0.3 && self.camera_height < 10.0) {
            return bad(
                "camera_height",
                self.camera_height.to_string(),
                "must be in (0.3, 10) m",
            );
        }
        if !(self.min_speed.is_finite() && self.min_speed >= 0.0 && self.min_speed <= self.max_speed) {
            return bad(
                "min_speed",
                self.min_speed.to_string(),
                "must be in [0, max_speed]",
            );
        }
        if !(self.max_speed.is_finite() && self.max_speed <= 40.0) {
            return bad("max_speed", self.max_speed.to_string(), "must be at most 40 m/s");
        }
        if !(self.max_curvature.is_finite() && (0.0..=0.05).contains(&self.max_curvature)) {
            return bad(
                "max_curvature",
                self.max_curvature.to_string(),
                "must be in [0, 0.05] 1/m",
            );
        }
        if !(self.parked_density.is_finite() && (0.0..=1.0).contains(&self.parked_density)) {
            return bad(
                "parked_density",
                self.parked_density.to_string(),
                "must be in [0, 1]",
            );
        }
        if !(self.traffic_gap.is_finite() && self.traffic_gap >= 5.0) {
            return bad(
                "traffic_gap",
                self.traffic_gap.to_string(),
                "must be at least 5 m",
            );
        }
        if !(self.view_distance.is_finite() && self.view_distance >= 20.0 && self.view_distance <= 1000.0) {
            return bad(
                "view_distance",
                self.view_distance.to_string(),
                "must be in [20, 1000] m",
            );
        }
        if !(self.noise_sigma.is_finite() && (0.0..=50.0).contains(&self.noise_sigma)) {
            return bad("noise_sigma", self.noise_sigma.to_string(), "must be in [0, 50]");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_round_trips_through_json() {
        let c = SynthConfig::default();
        c.validate().unwrap();
        let back: SynthConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        let partial: SynthConfig = serde_json::from_str(r#"{"seed": 7}"#).unwrap();
        assert_eq!(partial.seed, 7);
        assert_eq!(partial.frames, c.frames);
        assert_eq!(partial.scene, SceneKind::Urban);
        for spelling in ["traffic_jam", "traffic-jam"] {
            let jam: SynthConfig = serde_json::from_str(&format!(r#"{{"scene": "{spelling}"}}"#)).unwrap();
            assert_eq!(jam.scene, SceneKind::TrafficJam);
        }
        let jam = SynthConfig {
            scene: SceneKind::TrafficJam,
            ..c
        };
        let json = serde_json::to_string(&jam).unwrap();
        assert!(json.contains(r#""scene":"traffic_jam""#), "{json}");
        assert_eq!(jam.scene.to_string(), "traffic_jam");
        assert!(serde_json::from_str::<SynthConfig>(r#"{"scene": "jam"}"#).is_err());
    }

    #[test]
    fn bad_values_name_the_field() {
        let c = SynthConfig {
            scale: -1.0,
            ..SynthConfig::default()
        };
        let err = c.validate().unwrap_err().to_string();
        assert!(err.contains("scale") && err.contains("-1"), "{err}");
        let c = SynthConfig {
            sequences: 0,
            ..SynthConfig::default()
        };
        assert!(c.validate().is_err());
        let c = SynthConfig {
            sequences: 0,
            stop_sequence: true,
            ..SynthConfig::default()
        };
        assert!(c.validate().is_ok());
        assert!(serde_json::from_str::<SynthConfig>(r#"{"sead": 7}"#).is_err());
    }
}
