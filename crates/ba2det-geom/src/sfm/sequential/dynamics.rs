//! The dynamic tests: box tracks not admitted to pose estimation triangulated against the final poses, then points flagged dynamic for a high
//! reprojection error, for lying under the road, or for lying nearer than their box's ground contact.

use nalgebra::{Point3, Vector3};

use crate::Plane;
use crate::reconstruction::PointStatus;
use crate::triangulation::{TriangulationConfig, reprojection_errors, triangulate};

use super::solver::Solver;

impl Solver<'_> {
    /// Triangulates the tracks that fell inside boxes against the final poses, with no reprojection limit: the
    /// dynamic test judges them.
    pub(super) fn triangulate_box_tracks(&mut self) {
        let cfg = TriangulationConfig {
            max_reprojection_px: f64::INFINITY,
            ..self.config.triangulation
        };
        for t in 0..self.tracks.len() {
            if !self.tracks[t].in_box {
                continue;
            }
            if self.tracks[t].point.is_some() {
                // Admitted by the static test while registering (counted as triangulated).
                self.box_stats.tracks += 1;
                self.box_stats.triangulated += 1;
                continue;
            }
            let views = self.views(t, None);
            if views.len() < 2 {
                continue;
            }
            self.box_stats.tracks += 1;
            match triangulate(&self.k, &views, &cfg) {
                Ok(p) => {
                    self.box_stats.triangulated += 1;
                    self.add_point(t, p.position_in_world);
                }
                Err(_) => self.box_stats.low_parallax += 1,
            }
        }
    }

    /// Flags points whose reprojection RMSE (over all their registered sightings) exceeds the threshold, or which
    /// lie behind a camera, as dynamic.
    pub(super) fn flag_dynamic(&mut self) {
        for j in 0..self.points.len() {
            let t = self.points[j].track;
            let views = self.views(
                t,
                if self.tracks[t].in_box {
                    None
                } else {
                    Some(&self.points[j].rejected)
                },
            );
            let errors = reprojection_errors(&self.k, &views, &self.points[j].position);
            let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len().max(1) as f64).sqrt();
            if !rmse.is_finite() || rmse > self.config.dynamic_rmse_px {
                self.points[j].status = PointStatus::Dynamic;
                if self.tracks[t].in_box {
                    self.box_stats.dynamic_rmse += 1;
                }
            }
        }
    }

    /// A point seen inside boxes that lies under the road is impossible for a static point (a moving car
    /// triangulated with the wrong depth): flagged dynamic.
    ///
    /// Also the ground-contact test ([`crate::sfm::SfmConfig::contact_depth_ratio`]): in most of the frames where it applies, a
    /// point of a box must not be nearer than where the box's bottom edge meets the road.
    pub(super) fn flag_dynamic_objects(&mut self, plane: Option<&Plane>) {
        let Some(plane) = plane else { return };
        let contact = self.contact_depths(plane);
        for j in 0..self.points.len() {
            let t = self.points[j].track;
            if !self.tracks[t].in_box {
                continue;
            }
            let p = &self.points[j];
            if p.status == PointStatus::Dynamic {
                continue;
            }
            if plane.signed_distance(&p.position) < -self.config.below_ground_m {
                self.points[j].status = PointStatus::Dynamic;
                self.box_stats.dynamic_below_ground += 1;
                continue;
            }
            if self.config.contact_depth_ratio <= 0.0 {
                continue;
            }
            let track = &self.tracks[t];
            let (mut applicable, mut violated) = (0usize, 0usize);
            for (i, b) in track.boxes.iter().enumerate() {
                let f = track.track.first_frame + i;
                let (Some(b), Some(pose)) = (b, self.poses[f]) else {
                    continue;
                };
                let Some(z_contact) = contact[f][*b] else { continue };
                if z_contact > self.config.contact_max_depth_m {
                    continue;
                }
                applicable += 1;
                let depth = pose.transform_point(&p.position).z;
                if depth < self.config.contact_depth_ratio * z_contact - self.config.contact_depth_slack_m {
                    violated += 1;
                }
            }
            if violated > 0 && 2 * violated >= applicable {
                self.points[j].status = PointStatus::Dynamic;
                self.box_stats.dynamic_contact += 1;
            }
        }
    }

    /// Per frame and box: the depth (camera z) where the ray through the middle of the box's bottom edge meets
    /// the road, when that edge is likely the object's own ground contact: not at the image's bottom border (a
    /// truncated object) and not covered by another box reaching lower (an occluder).
    fn contact_depths(&self, plane: &Plane) -> Vec<Vec<Option<f64>>> {
        let (_, height) = self.image_size;
        let k = &self.k;
        self.frame_boxes
            .iter()
            .enumerate()
            .map(|(f, boxes)| {
                let Some(pose) = self.poses[f] else {
                    return vec![None; boxes.len()];
                };
                let world_from_camera = pose.inverse();
                let centre = Point3::from(world_from_camera.translation());
                boxes
                    .iter()
                    .enumerate()
                    .map(|(i, b)| {
                        let u = 0.5 * (b.x1 + b.x2);
                        let covered = boxes.iter().enumerate().any(|(j, o)| {
                            j != i
                                && o.y2 > b.y2
                                && o.y1 < b.y2
                                && o.x2.min(b.x2) - o.x1.max(b.x1)
                                    > self.config.contact_occluder_overlap * (b.x2 - b.x1)
                        });
                        if covered || b.y2 >= height - self.config.contact_bottom_margin_px || b.y2 <= k.cy {
                            return None;
                        }
                        let ray = Vector3::new((u - k.cx) / k.fx, (b.y2 - k.cy) / k.fy, 1.0);
                        let direction = world_from_camera.transform_vector(&ray);
                        let along = plane.normal.dot(&direction);
                        if along >= -1e-9 {
                            return None;
                        }
                        let s = -plane.signed_distance(&centre) / along;
                        let hit = centre + direction * s;
                        Some(pose.transform_point(&hit).z)
                    })
                    .collect()
            })
            .collect()
    }
}
