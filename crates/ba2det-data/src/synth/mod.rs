//! The synthetic driving-video generator: ba2det's embedded default dataset.
//!
//! A camera 1.65 m above the road drives along a curving street (two lanes each way, parking strips at both
//! kerbs) past textured buildings, trees, street lights and signs. [`SynthConfig::scene`] picks the traffic:
//!
//! - [`SceneKind::Urban`] (the default): the ego car drives at 8–15 m/s (10 fps) past parked cars on both kerbs
//!   and moving traffic at its own speeds (oncoming, overtaking, a leader ahead).
//! - [`SceneKind::TrafficJam`] (`ba2det-cli synth --scene traffic-jam`): dense stop-and-go traffic, the hard
//!   case for structure-from-motion with 2D boxes masked out:
//!   - bumper-to-bumper queues in all four lanes (gaps at rest 1.2–4 m): the ego lane ahead of the ego car
//!     (the leader 3–6 m ahead of the camera) and the lane to its left follow the ego car's own speed profile,
//!     each vehicle up to 0.8 s earlier or later, so their speeds stay within ±2 m/s of the ego car's (peak
//!     accelerations ≤ 2 m/s²); the two oncoming queues crawl on slow profiles of their own (≤ 3 m/s);
//!   - near the camera the two adjacent queues hold 35 % vans and 25 % trucks (elsewhere 18 % and 10 %); along
//!     the ego car's path 60 % of the right kerb is lined with parked (static) cars and delivery vans and
//!     trucks (30 % and 10 %), elsewhere 30 % of the kerbs with the urban mix. The 2D boxes cover about half of
//!     each frame (≥ 40 % on average, checked by a test; [`RenderedFrame::box_coverage`]);
//!   - the ego car stops and goes between 0 and 8 m/s: cruise speeds 3–7 m/s, standstills of 1–4 s (one of
//!     1.5–3.5 s always starts 20–50 % into the sequence), some slow-downs ending in a crawl.
//!
//!   The labels, `meta/` (queued vehicles are `moving`; parked ones are not) and the file layout are the urban
//!   scene's; `min_speed`, `max_speed`, `traffic_gap`, `parked_density` and the stop sequence's braking apply to
//!   the urban scene only.
//!
//! Every frame is rendered by this module's own rasteriser ([`raster`](self)): perspective-correct
//! textures with mip levels, Lambert shading, blob shadows under vehicles, fog, exposure changes, and
//! sensor noise — and an **object-id buffer**, from which the ground truth is derived exactly:
//!
//! - the 2D box of an object is the box of its *visible* pixels in the id buffer;
//! - its occlusion level compares those pixels with the pixels it would cover alone ([`occlusion_level`]);
//! - its truncation is the fraction of its projected 3D box outside the image ([`truncation`]);
//! - its 3D box (KITTI convention, camera frame of each frame) contains the rendered model tightly.
//!
//! Everything is a pure function of [`SynthConfig`] (ChaCha8 streams per sequence, hashed per-pixel noise, a
//! fixed triangle order): the same config gives byte-identical files, whatever the thread count.
//!
//! ```no_run
//! use ba2det_data::synth::{SequenceGenerator, SynthConfig};
//!
//! let config = SynthConfig { frames: 10, scale: 0.5, ..SynthConfig::default() };
//! let sequence = SequenceGenerator::new(&config, 0)?;
//! let frame = sequence.render_frame(0)?;
//! for object in &frame.objects {
//!     println!("track {} {:?} at {:?}", object.track_id, object.class, object.box2d);
//! }
//! # Ok::<(), ba2det_data::synth::SynthError>(())
//! ```
//!
//! Split by role: [`config`](SynthConfig) (what to generate), `scene` (road, street furniture, vehicles and
//! their motion), `jam` (the traffic jam's queues and ego profile), `timeline` (stop-and-go speed profiles), `vehicle` (car/van/truck models), `texture` and `noise` (procedural textures), `mesh` and
//! `raster` (geometry and the rasteriser), `frame` (one frame and its labels), `dataset` (files on disk) and
//! `overview` (the picture of a sequence).

mod config;
mod dataset;
mod frame;
mod jam;
mod mesh;
mod noise;
mod overview;
mod raster;
mod road;
mod scene;
#[cfg(test)]
mod tests;
mod texture;
mod timeline;
mod vehicle;

pub use config::{KITTI_CX, KITTI_CY, KITTI_FOCAL, KITTI_HEIGHT, KITTI_WIDTH, SceneKind, SynthConfig};
pub use dataset::{
    DatasetSummary, Progress, SYNTH_CONFIG_FILE, SequenceSummary, generate_dataset, render_and_open,
    synth_calib,
};
pub use frame::{
    FULLY_VISIBLE_MAX_OCCLUDED, ObjectLabel, PARTLY_OCCLUDED_MAX_OCCLUDED, RenderedFrame, SequenceGenerator,
    TrackInfo, kitti_camera, occlusion_level, truncation,
};
pub use overview::{annotated_frame, overview_image};

use crate::DatasetError;
use crate::viz::VizError;

/// What can go wrong generating a synthetic dataset.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A config field (or a requested index) is out of range.
    #[error("synthetic data config: `{field}` = {value}: {reason}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// Its value.
        value: String,
        /// What is wrong.
        reason: &'static str,
    },
    /// The output folder holds something other than a synthetic dataset.
    #[error("{path}: {reason}")]
    OutputFolder {
        /// The folder.
        path: std::path::PathBuf,
        /// Why it cannot be used.
        reason: String,
    },
    /// Writing a file failed.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The camera could not be scaled.
    #[error(transparent)]
    Geometry(#[from] ba2det_geom::GeometryError),
    /// Drawing the overview failed.
    #[error(transparent)]
    Viz(#[from] VizError),
}
