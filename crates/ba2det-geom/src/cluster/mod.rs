//! DoubleClustering: from a reconstruction and the video's 2D boxes to one point cluster per object.
//!
//! - **Stage 1, local** ([`local`]): for each 2D box of each frame, the static points observed inside it, minus
//!   the ground, split into connected components under a class radius ([`components`]); the nearest large
//!   component whose projection fills the box is the object, the rest (objects seen through the box, background)
//!   is dropped.
//! - **Stage 2, global** ([`global`]): the per-frame clusters of one 2D track are merged by voting (a point stays
//!   when most boxes that saw it chose it) and reduced to their best-voted component; tracks that never share a
//!   frame and whose clusters overlap are one object re-found after an occlusion; clusters larger than the class
//!   allows, mostly dynamic ones, and tiny ones are flagged.
//!
//! Assumes the reconstruction's world frame has y pointing roughly down (KITTI camera-0 style) for the
//! bird's-eye-view tests, and that `box_index` of each observation indexes the same per-frame box lists that are
//! passed here. [`synthetic`] builds reconstructions with known ground truth for tests and measurements.

pub mod components;
pub mod config;
pub mod global;
pub mod local;
pub mod synthetic;

pub use components::radius_components;
pub use config::{ClusterConfig, GlobalClusterConfig, LocalClusterConfig};
pub use global::{ClusterOutcome, ObjectCluster, double_cluster};
pub use local::{BoxPointIndex, LocalCluster, cluster_box};

#[cfg(test)]
mod tests {
    use super::synthetic::{PseudoQuality, SceneConfig, SyntheticScene, WorldPseudoBox, evaluate};
    use super::*;
    use crate::boxfit::{BoxFitConfig, fit_objects};
    use crate::track2d::{Track2dConfig, link_tracks};

    struct Run {
        scene: SyntheticScene,
        objects: Vec<ObjectCluster>,
        quality: PseudoQuality,
    }

    fn run(seed: u64) -> Run {
        let scene = SyntheticScene::generate(&SceneConfig {
            seed,
            ..SceneConfig::default()
        })
        .unwrap();
        let tracks = link_tracks(
            &scene.boxes_per_frame,
            &scene.reconstruction,
            &Track2dConfig::default(),
        );
        let fit_config = BoxFitConfig::default();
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
        let pseudo: Vec<WorldPseudoBox> = fits
            .iter()
            .flatten()
            .map(|fit| WorldPseudoBox {
                fit: *fit,
                score: fit.point_count as f64,
            })
            .collect();
        let quality = evaluate(&scene, &pseudo, 50.0);
        Run {
            scene,
            objects,
            quality,
        }
    }

    #[test]
    fn complete_static_cars_meet_the_quality_bar() {
        for seed in [11, 12] {
            let q = run(seed).quality;
            println!("seed {seed}: {q:?}");
            assert!(
                q.complete_boxes >= 5,
                "seed {seed}: only {} complete boxes: {q:?}",
                q.complete_boxes
            );
            assert!(
                q.complete_ap_bev50 >= 0.8,
                "seed {seed}: BEV AP@0.5 {:.3}: {q:?}",
                q.complete_ap_bev50
            );
            assert!(
                q.complete_median_centre_error <= 0.3,
                "seed {seed}: centre error {:.3}: {q:?}",
                q.complete_median_centre_error
            );
        }
    }

    #[test]
    fn clusters_hold_only_their_own_car() {
        let r = run(13);
        let mut purities = Vec::new();
        for object in r.objects.iter().filter(|o| o.outcome == ClusterOutcome::Object) {
            let mut counts = std::collections::HashMap::new();
            for &p in &object.points {
                *counts.entry(r.scene.point_objects[p]).or_insert(0usize) += 1;
            }
            let best = counts
                .iter()
                .filter(|(k, _)| k.is_some())
                .map(|(_, c)| *c)
                .max()
                .unwrap_or(0);
            purities.push(best as f64 / object.points.len() as f64);
        }
        purities.sort_by(f64::total_cmp);
        let worst_decile = purities[purities.len() / 10];
        assert!(purities.len() >= 10, "{} objects", purities.len());
        assert!(
            worst_decile >= 0.95,
            "10th-percentile purity {worst_decile:.3}: {purities:?}"
        );
    }

    #[test]
    fn moving_cars_are_flagged_and_get_no_static_cluster() {
        let r = run(14);
        for object in &r.objects {
            let track_ids: Vec<Option<i64>> = object
                .boxes
                .iter()
                .map(|b| r.scene.boxes_per_frame[b.frame][b.box_index].track_id)
                .collect();
            let moving = track_ids.iter().any(|id| r.scene.is_moving(*id));
            if moving && object.boxes.len() >= 5 {
                assert_eq!(
                    object.outcome,
                    ClusterOutcome::Moving,
                    "object {} ({:?}) dynamic {:.2}",
                    object.id,
                    track_ids[0],
                    object.dynamic_fraction
                );
            }
        }
    }

    #[test]
    fn side_by_side_cars_are_not_one_object() {
        let r = run(15);
        // No plausible object may hold points of two ground-truth cars in bulk.
        for object in r.objects.iter().filter(|o| o.outcome == ClusterOutcome::Object) {
            let mut counts = std::collections::HashMap::new();
            for &p in &object.points {
                if let Some(o) = r.scene.point_objects[p] {
                    *counts.entry(o).or_insert(0usize) += 1;
                }
            }
            let big = counts.values().filter(|&&c| c >= 10).count();
            assert!(big <= 1, "object {} mixes cars: {counts:?}", object.id);
        }
    }
}
