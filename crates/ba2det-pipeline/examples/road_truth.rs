//! What the road candidates of a reconstruction of a rendered sequence really are: for every point not flagged
//! dynamic that is seen outside the 2D boxes in the road window of the camera-height fit (`[sfm.ground_fit]`), the
//! rendering's object-id buffer says whether those pixels show a vehicle, and the rendered scene's road says how
//! high above the road the point lies. Points are split by that, by whether their track ever lies in a box (box
//! tracks are no road candidates today) and by height band; each class prints its count and heights. Both worlds
//! are the camera frame of frame 0; the reconstruction is scaled by the scale of the similarity that aligns its
//! camera centres with the true ones.
//!
//! ```text
//! target/release/ba2det-cli synth --scene traffic-jam --seed 513 --sequences 1 --frames 100 --out DATA
//! target/release/ba2det-cli reconstruct --data DATA --out RUN
//! target/release/examples/road_truth --data DATA --reconstruction RUN/reconstruction/0000/reconstruction.json
//! ```

use std::path::PathBuf;

use ba2det_data::synth::{SequenceGenerator, SynthConfig};
use ba2det_geom::Reconstruction;
use ba2det_geom::reconstruction::PointStatus;
use ba2det_geom::sfm::SfmConfig;
use clap::Parser;

#[derive(Parser)]
struct Args {
    /// The rendered dataset (with its `synth.json`).
    #[arg(long)]
    data: PathBuf,
    /// A reconstruction of its sequence 0 (`reconstruction.json`).
    #[arg(long)]
    reconstruction: PathBuf,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let config: SynthConfig = serde_json::from_str(&std::fs::read_to_string(args.data.join("synth.json"))?)?;
    let recon: Reconstruction = serde_json::from_str(&std::fs::read_to_string(&args.reconstruction)?)?;
    let generator = SequenceGenerator::new(&config, 0)?;
    let g = SfmConfig::default().ground_fit;
    let camera = recon.camera;
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let k = camera.intrinsics;
    let in_roi = |x: f64, y: f64| {
        y > k.cy + g.roi_below_centre_frac * h && (x - k.cx).abs() < g.roi_half_width_frac * w
    };
    // The similarity from the reconstruction's world to the true world: from the camera centres.
    let est: Vec<(usize, nalgebra::Point3<f64>)> = recon
        .frames
        .iter()
        .filter_map(|f| {
            f.camera_from_world
                .map(|p| (f.index, nalgebra::Point3::from(p.inverse().translation())))
        })
        .collect();
    let truth: Vec<nalgebra::Point3<f64>> = est
        .iter()
        .map(|(i, _)| nalgebra::Point3::from(generator.world_from_camera(*i).translation()))
        .collect();
    let est_only: Vec<nalgebra::Point3<f64>> = est.iter().map(|(_, p)| *p).collect();
    let sim = ba2det_geom::align::umeyama(&est_only, &truth, true)?;
    println!(
        "alignment scale {:.4} (camera 0 {:.3} m above the road)",
        sim.scale,
        generator.height_above_road(&nalgebra::Point3::origin())
    );
    let frames: Vec<_> = (0..generator.frames())
        .map(|f| generator.render_frame(f))
        .collect::<Result<_, _>>()?;
    // Per class: heights (true world, y down: road at the camera's height under frame 0).
    let mut classes: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    for p in &recon.points {
        if p.status == PointStatus::Dynamic {
            continue;
        }
        let box_track = p.observations.iter().any(|o| o.box_index.is_some());
        let roi: Vec<_> = p
            .observations
            .iter()
            .filter(|o| o.box_index.is_none() && in_roi(o.pixel.x, o.pixel.y))
            .collect();
        if roi.is_empty() {
            continue;
        }
        let vehicle = roi
            .iter()
            .filter(|o| {
                frames[o.frame]
                    .track_at(o.pixel.x as u32, o.pixel.y as u32)
                    .is_some()
            })
            .count();
        // Both worlds are the camera frame of frame 0 (a camera path close to a line leaves the rotation of a
        // fitted similarity free about it): only the scale is applied.
        let world = nalgebra::Point3::from(p.position_in_world.coords * sim.scale);
        let class = match (2 * vehicle > roi.len(), box_track) {
            (true, false) => "vehicle, outside boxes",
            (true, true) => "vehicle, box track",
            (false, false) => "scene, outside boxes",
            (false, true) => "scene, box track",
        };
        let height = generator.height_above_road(&world);
        let band = if height.abs() < 0.05 {
            "road ±5 cm"
        } else if height.abs() < 0.2 {
            "5–20 cm"
        } else {
            "> 20 cm"
        };
        classes
            .entry(format!("{class}, {band}"))
            .or_default()
            .push(height);
    }
    for (class, hs) in &classes {
        let mut s = hs.clone();
        s.sort_by(f64::total_cmp);
        println!(
            "{class:34} {:5} points, height median {:+.3} m (min {:+.3}, max {:+.3})",
            s.len(),
            s[s.len() / 2],
            s[0],
            s[s.len() - 1]
        );
    }
    Ok(())
}
