//! Measures DoubleClustering + box fitting on synthetic reconstructions with known ground truth.
//!
//! ```text
//! cargo run --release -p ba2det-geom --example pseudo_boxes_synthetic -- [seeds…] [--verbose]
//!     [--noise METRES] [--density POINTS_PER_M2] [--debug-track ID]
//! ```
//! Prints, per seed (default 101 to 105), the BEV AP@0.5 and median centre error of the complete pseudo boxes of
//! static cars within 50 m, and the recall of all static cars within 50 m at BEV IoU 0.5 (see
//! `cluster::synthetic::evaluate`). It only prints, so it takes no output folder.

use ba2det_geom::boxfit::{BoxFitConfig, fit_objects};
use ba2det_geom::cluster::synthetic::{SceneConfig, SyntheticScene, WorldPseudoBox, evaluate};
use ba2det_geom::cluster::{ClusterConfig, double_cluster};
use ba2det_geom::iou::bev_iou;
use ba2det_geom::track2d::{Track2dConfig, link_tracks};
use clap::Parser;

/// DoubleClustering + box fitting on synthetic reconstructions with known ground truth.
#[derive(Parser)]
struct Args {
    /// Seeds of the synthetic scenes (none: 101 to 105).
    seeds: Vec<u64>,
    /// Prints every fitted object against its ground truth.
    #[arg(long)]
    verbose: bool,
    /// Position noise of the reconstructed points, metres (default: `SceneConfig::default`'s).
    #[arg(long)]
    noise: Option<f64>,
    /// Points per square metre of car surface (default: `SceneConfig::default`'s).
    #[arg(long)]
    density: Option<f64>,
    /// Prints the clustering of this ground-truth track.
    #[arg(long)]
    debug_track: Option<i64>,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let verbose = args.verbose;
    let mut seeds = args.seeds.clone();
    if seeds.is_empty() {
        seeds = vec![101, 102, 103, 104, 105];
    }
    let fit_config = BoxFitConfig::default();
    let mut sums = [0.0; 3];
    for &seed in &seeds {
        let defaults = SceneConfig::default();
        let scene_config = SceneConfig {
            seed,
            position_noise: args.noise.unwrap_or(defaults.position_noise),
            car_density: args.density.unwrap_or(defaults.car_density),
            ..defaults
        };
        let scene = SyntheticScene::generate(&scene_config)?;
        let tracks = link_tracks(
            &scene.boxes_per_frame,
            &scene.reconstruction,
            &Track2dConfig::default(),
        );
        let objects = double_cluster(
            &scene.reconstruction,
            &scene.boxes_per_frame,
            &tracks,
            &ClusterConfig::default(),
            &fit_config.priors,
        );
        let fits = fit_objects(
            &scene.reconstruction,
            &objects,
            &scene.boxes_per_frame,
            &fit_config,
        );
        if let Some(debug) = args.debug_track {
            let config = ClusterConfig::default();
            let index = ba2det_geom::cluster::BoxPointIndex::new(&scene.reconstruction);
            let own_total = scene
                .point_objects
                .iter()
                .filter(|o| **o == Some(debug as usize))
                .count();
            println!("track {debug}: {own_total} reconstructed points on the car");
            for t in tracks.iter().filter(|t| t.label_track_id == Some(debug)) {
                for &at in &t.boxes {
                    let b = &scene.boxes_per_frame[at.frame][at.box_index];
                    let local = ba2det_geom::cluster::cluster_box(
                        &scene.reconstruction,
                        &index,
                        at,
                        &b.bbox,
                        0.9,
                        &config.local,
                    );
                    let own = |v: &[usize]| {
                        v.iter()
                            .filter(|&&p| scene.point_objects[p] == Some(debug as usize))
                            .count()
                    };
                    println!(
                        "  frame {:2} box {:?} cand {:3} (own {:3}) chosen {:3} (own {:3}) depth {:.1} fill {:.2}",
                        at.frame,
                        b.bbox,
                        local.candidates.len(),
                        own(&local.candidates),
                        local.points.len(),
                        own(&local.points),
                        local.median_depth,
                        local.fill
                    );
                }
            }
        }
        if verbose {
            for (object, fit) in objects.iter().zip(&fits) {
                let b = object.boxes[0];
                let id = scene.boxes_per_frame[b.frame][b.box_index].track_id;
                let truth = scene
                    .objects
                    .iter()
                    .find(|o| Some(o.track_id) == id)
                    .map(|o| o.boxes_in_world[0]);
                let range = truth.map_or(f64::NAN, |t| scene.distance_to_trajectory(&t.bottom_center));
                match fit {
                    Some(f) => println!(
                        "  obj {:>2} track {:?} range {:5.1} pts {:4} span {:5.1}° observed l {:.2} w {:.2} h {:.2} complete {} IoU {:.2}",
                        object.id,
                        id,
                        range,
                        f.point_count,
                        f.view_span.to_degrees(),
                        f.observed.length,
                        f.observed.width,
                        f.observed.height,
                        f.complete,
                        truth.map_or(f64::NAN, |t| bev_iou(&t, &f.box_in_world))
                    ),
                    None => println!(
                        "  obj {:>2} track {:?} range {:5.1} {:?} boxes {}",
                        object.id,
                        id,
                        range,
                        object.outcome,
                        object.boxes.len()
                    ),
                }
            }
        }
        let pseudo: Vec<WorldPseudoBox> = fits
            .iter()
            .flatten()
            .map(|fit| WorldPseudoBox {
                fit: *fit,
                score: fit.point_count as f64,
            })
            .collect();
        let q = evaluate(&scene, &pseudo, 50.0);
        println!(
            "seed {seed}: static cars ≤ 50 m {:2}, complete {:2} (targets {:2}): BEV AP@0.5 {:.3}, median centre error {:.3} m, median yaw error {:.2}° | recall of all static cars @ BEV 0.5 {:.3}",
            q.static_cars,
            q.complete_boxes,
            q.complete_targets,
            q.complete_ap_bev50,
            q.complete_median_centre_error,
            q.complete_median_yaw_error_deg,
            q.recall_all_bev50
        );
        sums[0] += q.complete_ap_bev50;
        sums[1] += q.complete_median_centre_error;
        sums[2] += q.recall_all_bev50;
    }
    let n = seeds.len() as f64;
    println!(
        "mean over {} seeds: AP {:.3}, centre error {:.3} m, recall {:.3}",
        seeds.len(),
        sums[0] / n,
        sums[1] / n,
        sums[2] / n
    );
    Ok(())
}
