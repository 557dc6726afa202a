//! Pseudo-label quality on the rendered synthetic dataset: render (`ba2det_data::synth`), reconstruct
//! (`ba2det_pipeline::reconstruct`, dataset poses held fixed), pseudo-label, and score against the hidden 3D
//! labels with `ba2det_eval::pseudo_label_quality` (static cars, depth ≤ 50 m, BEV IoU 0.5).
//!
//! ```text
//! cargo run --release -p ba2det-pipeline --example pseudo_synth -- [--frames N] [--out DIR] [seeds…]
//! ```
//! Writes each seed's dataset and pseudo-label outputs under `OUT/SEED/` (`--out`, default
//! `/tmp/ba2det-pseudo-synth`); seeds default to 201 202 203. Also prints, against the hidden truth, the static
//! points per parked car and the share of points on moving cars flagged dynamic.
//! Tuning flags: `--box-cell PX --box-fast T --box-eig E` (tracker inside boxes), `--contact R` (ground-contact
//! ratio, 0 off), `--no-refine` (no face refinement against the 2D boxes), `--silhouette` (scale the projections by the
//! renderer's silhouette ratio 0.966 × 0.936 before comparing), `--min-gain G` (refinement's minimum gain),
//! `--keep-above A` (boxes agreeing this well are not refined), `--min-agreement A` (completeness
//! gate on the 2D agreement, 0 off), `--min-span DEG --min-points N --min-extent F` (the other completeness
//! criteria), `--dump-corners FRAME` (a PNG of the live tracks); `--diag` prints every object and moving track,
//! `--diag-track ID` (with `--diag`) the per-box stage-1 figures and cluster points of one label track. `--help`
//! lists them all. Real 2D boxes: `--dilate-px D` grows every 2D box by D px per side, `--jitter-px S` moves each
//! edge by a normal draw of S px (both before reconstruction and labelling), `--edge-tolerance PX` sets the
//! agreement's edge tolerance (`AgreementConfig::edge_tolerance_px`).

use std::path::PathBuf;

use ba2det_data::kitti::{KittiObject, TrackingDataset};
use ba2det_data::synth::{SynthConfig, generate_dataset};
use ba2det_eval::{FrameKey, Frames, GtObject, MotionFilter, PseudoLabelConfig, pseudo_label_quality};
use ba2det_geom::sfm::{PoseMode, SfmConfig, SfmOutcome};
use ba2det_pipeline::pseudo::{
    IncompletePolicy, PseudoConfig, frame_labels, pseudo_label, write_pseudo_labels,
};
use ba2det_pipeline::reconstruct::{open_sequences, run_sfm};
use clap::Parser;

/// Pseudo-label quality on rendered synthetic videos, scored against their hidden 3D labels.
#[derive(Parser)]
struct Args {
    /// Grows every 2D box by this many pixels on each side (clipped to the image) before reconstruction and
    /// labelling: annotated or detected boxes are looser than a projection.
    #[arg(long, default_value_t = 0.0)]
    dilate_px: f64,
    /// Moves each edge of every 2D box by a normal draw of this standard deviation, pixels (seeded by the video's
    /// seed), after `--dilate-px`.
    #[arg(long, default_value_t = 0.0)]
    jitter_px: f64,
    /// Edge tolerance of the 2D agreement (`AgreementConfig::edge_tolerance_px`).
    #[arg(long)]
    edge_tolerance: Option<f64>,
    /// Seeds of the synthetic videos, one video each (none: 201 202 203).
    seeds: Vec<u64>,
    /// Frames rendered per video.
    #[arg(long, default_value_t = 40)]
    frames: usize,
    /// Folder that receives each seed's dataset and pseudo labels, in `SEED/`.
    #[arg(long, default_value = "/tmp/ba2det-pseudo-synth")]
    out: PathBuf,
    /// Tracker cell size inside boxes, pixels (`KltConfig::box_cell_size`).
    #[arg(long)]
    box_cell: Option<u32>,
    /// Tracker FAST threshold inside boxes (`KltConfig::box_fast_threshold`).
    #[arg(long)]
    box_fast: Option<f32>,
    /// Tracker minimum eigenvalue inside boxes (`KltConfig::box_min_eigenvalue`).
    #[arg(long)]
    box_eig: Option<f32>,
    /// Ground-contact depth ratio (`SfmConfig::contact_depth_ratio`); 0: off.
    #[arg(long)]
    contact: Option<f64>,
    /// Writes `corners_FRAME.png`, the live tracks of this frame, into the seed's folder.
    #[arg(long)]
    dump_corners: Option<usize>,
    /// No face refinement of the fitted boxes against the 2D boxes.
    #[arg(long)]
    no_refine: bool,
    /// Completeness gate on the 2D agreement (`CompletenessConfig::min_agreement`); 0: off.
    #[arg(long)]
    min_agreement: Option<f64>,
    /// Scales the projected boxes by the renderer's silhouette ratio 0.966 × 0.936 before comparing them with
    /// the 2D boxes.
    #[arg(long)]
    silhouette: bool,
    /// Boxes agreeing at least this well with the 2D boxes are not refined (`RefineConfig::keep_above`).
    #[arg(long)]
    keep_above: Option<f64>,
    /// The refinement's minimum gain in agreement (`RefineConfig::min_gain`).
    #[arg(long)]
    min_gain: Option<f64>,
    /// Completeness: minimum view span, degrees (`CompletenessConfig::min_view_span_deg`).
    #[arg(long)]
    min_span: Option<f64>,
    /// Completeness: minimum cluster points (`CompletenessConfig::min_points`).
    #[arg(long)]
    min_points: Option<usize>,
    /// Completeness: minimum observed extent as a fraction of the box (`CompletenessConfig::min_extent_fraction`).
    #[arg(long)]
    min_extent: Option<f64>,
    /// Prints every object and moving track against the hidden truth.
    #[arg(long)]
    diag: bool,
    /// With `--diag`: the per-box stage-1 figures and cluster points of this label track.
    #[arg(long)]
    diag_track: Option<String>,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let frames = args.frames;
    let mut seeds = args.seeds.clone();
    if seeds.is_empty() {
        seeds = vec![201, 202, 203];
    }
    // Every seed's GT, complete labels and all fitted labels, for the pooled summary.
    let mut pooled: (Frames<GtObject>, Frames<KittiObject>, Frames<KittiObject>) =
        (Frames::new(), Frames::new(), Frames::new());
    let mut pooled_seeds = 0usize;
    let eval = PseudoLabelConfig {
        bev_iou_thresholds: vec![0.5],
        error_match_iou: 0.5,
        max_distance: Some(50.0),
        motion: MotionFilter::Static,
        ..PseudoLabelConfig::default()
    };
    for seed in seeds {
        let dir = args.out.join(seed.to_string());
        let data = dir.join("data");
        let start = std::time::Instant::now();
        generate_dataset(
            &SynthConfig {
                seed,
                sequences: 1,
                frames,
                ..SynthConfig::default()
            },
            &data,
            &mut |_| {},
        )?;
        let render_s = start.elapsed().as_secs_f64();
        let mut input = open_sequences(&data, None)?.remove(0);
        let mut sequence = TrackingDataset::open(&data)?.load_sequence(&input.name)?;
        // The hidden truth keeps the rendered 2D boxes.
        let truth_labels = sequence.labels.clone();
        if args.dilate_px != 0.0 || args.jitter_px != 0.0 {
            perturb_boxes(&mut input, &mut sequence, args.dilate_px, args.jitter_px, seed)?;
        }
        let mut sfm = SfmConfig {
            pose_mode: PoseMode::Given,
            ..SfmConfig::default()
        };
        if let Some(v) = args.box_cell {
            sfm.klt.box_cell_size = v;
        }
        if let Some(v) = args.box_fast {
            sfm.klt.box_fast_threshold = v;
        }
        if let Some(v) = args.contact {
            sfm.contact_depth_ratio = v;
        }
        if let Some(v) = args.box_eig {
            sfm.klt.box_min_eigenvalue = v;
        }
        if let Some(frame) = args.dump_corners {
            dump_corners(&input, &sfm.klt, frame, &dir.join(format!("corners_{frame}.png")))?;
        }
        let start = std::time::Instant::now();
        let (outcome, _) = run_sfm(&input, &sfm, &|_, _| {})?;
        let sfm_s = start.elapsed().as_secs_f64();
        let SfmOutcome::Reconstructed(result) = outcome else {
            println!("seed {seed}: reconstruction skipped");
            continue;
        };
        let reconstruction = &result.reconstruction;
        println!(
            "  box tracks: {:?}; ground plane {:?}, rmse {:.3} px",
            result.stats.box_tracks,
            reconstruction
                .ground_plane
                .map(|g| (g.normal.into_inner(), g.offset)),
            result.stats.reprojection_rmse_px
        );
        println!(
            "  ground: {} frames gave road candidates, camera height over the road plane fitted in the camera frame {:?}, {} ground points",
            result.stats.ground_fits, result.stats.frame_height_median, result.stats.ground_points
        );
        let labels = frame_labels(&sequence);
        let start = std::time::Instant::now();
        let mut base = PseudoConfig::default();
        if args.no_refine {
            base.boxfit.refine.enabled = false;
        }
        if let Some(v) = args.min_agreement {
            base.boxfit.completeness.min_agreement = v;
        }
        if args.silhouette {
            // The renderer's cars are rounder than their boxes (`examples/box_projection_bias`).
            base.boxfit.agreement.silhouette_scale = [0.966, 0.936];
        }
        if let Some(v) = args.keep_above {
            base.boxfit.refine.keep_above = v;
        }
        if let Some(v) = args.edge_tolerance {
            base.boxfit.agreement.edge_tolerance_px = v;
        }
        if let Some(v) = args.min_gain {
            base.boxfit.refine.min_gain = v;
        }
        if let Some(v) = args.min_span {
            base.boxfit.completeness.min_view_span_deg = v;
        }
        if let Some(v) = args.min_points {
            base.boxfit.completeness.min_points = v;
        }
        if let Some(v) = args.min_extent {
            base.boxfit.completeness.min_extent_fraction = v;
        }
        let complete = pseudo_label(&sequence.name, reconstruction, &labels, &base)?;
        let pseudo_s = start.elapsed().as_secs_f64();
        let fitted_config = PseudoConfig {
            incomplete: IncompletePolicy::FittedBox,
            ..base.clone()
        };
        let fitted = pseudo_label(&sequence.name, reconstruction, &labels, &fitted_config)?;
        write_pseudo_labels(&dir.join("pseudo"), reconstruction, &complete, Some(&labels))?;

        let meta = sequence.meta.clone().unwrap_or_default();
        // Keyed by seed and sequence, so that the frames of every seed can also be pooled.
        let key_name = format!("{seed}/{}", sequence.name);
        let mut gt: Frames<GtObject> = Frames::new();
        for l in &truth_labels {
            gt.entry(FrameKey::new(&key_name, l.frame))
                .or_default()
                .push(GtObject {
                    object: l.object.clone(),
                    track_id: Some(l.track_id),
                    moving: meta.is_moving(l.track_id),
                });
        }
        let as_frames = |lines: &[ba2det_data::kitti::TrackedObject]| {
            let mut f: Frames<KittiObject> = Frames::new();
            for l in lines {
                f.entry(FrameKey::new(&key_name, l.frame))
                    .or_default()
                    .push(l.object.clone());
            }
            f
        };
        let (complete_frames, fitted_frames) = (as_frames(&complete.labels), as_frames(&fitted.labels));
        let c = pseudo_label_quality(&gt, &complete_frames, &eval, |_| true);
        let a = pseudo_label_quality(&gt, &fitted_frames, &eval, |_| true);
        pooled.0.extend(gt);
        pooled.1.extend(complete_frames);
        pooled.2.extend(fitted_frames);
        pooled_seeds += 1;
        print_point_diagnostics(seed, reconstruction, &sequence, &complete, &args);
        let counts = complete.provenance.counts;
        println!(
            "seed {seed}: {} frames, {} points (render {render_s:.0} s, SfM {sfm_s:.1} s, pseudo {pseudo_s:.2} s); objects complete/incomplete/2D/moving/rejected {counts:?}",
            reconstruction.frames.len(),
            reconstruction.points.len()
        );
        println!(
            "  complete labels: {} lines vs {} static GT lines ≤ 50 m: precision@BEV0.5 {:.3}, recall {:.3}, median centre error {:.3} m, median yaw error mod π {:.1}°",
            c.num_labels,
            c.num_gt,
            c.recall[0].precision,
            c.recall[0].recall,
            c.center_error_m.median.unwrap_or(f64::NAN),
            c.yaw_error_mod_pi_rad.median.unwrap_or(f64::NAN).to_degrees()
        );
        println!(
            "  all fitted labels: {} lines: recall of static cars ≤ 50 m @BEV0.5 {:.3}, precision {:.3}, median centre error {:.3} m",
            a.num_labels,
            a.recall[0].recall,
            a.recall[0].precision,
            a.center_error_m.median.unwrap_or(f64::NAN)
        );
    }
    if pooled_seeds > 1 {
        let c = pseudo_label_quality(&pooled.0, &pooled.1, &eval, |_| true);
        let a = pseudo_label_quality(&pooled.0, &pooled.2, &eval, |_| true);
        println!(
            "pooled over {pooled_seeds} seeds: complete labels {} lines, precision@BEV0.5 {:.3}, recall {:.3}, median centre error {:.3} m, median yaw error mod π {:.1}°; all fitted {} lines, recall {:.3}, precision {:.3}",
            c.num_labels,
            c.recall[0].precision,
            c.recall[0].recall,
            c.center_error_m.median.unwrap_or(f64::NAN),
            c.yaw_error_mod_pi_rad.median.unwrap_or(f64::NAN).to_degrees(),
            a.num_labels,
            a.recall[0].recall,
            a.recall[0].precision
        );
    }
    Ok(())
}

/// Makes the rendered 2D boxes look like annotated or detected ones: each box grows by `dilate_px` per side and
/// each edge moves by a normal draw of standard deviation `jitter_px` (a generator seeded by `seed`), clipped to
/// the image. The labels and the reconstruction's input get the same boxes (the input's boxes of a frame are its
/// labels in file order).
fn perturb_boxes(
    input: &mut ba2det_pipeline::reconstruct::SequenceInput,
    sequence: &mut ba2det_data::kitti::dataset::Sequence,
    dilate_px: f64,
    jitter_px: f64,
    seed: u64,
) -> Result<(), Box<dyn std::error::Error>> {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x6a17_7e55);
    let noise = Normal::new(0.0, jitter_px.max(0.0))?;
    let (width, height) = (
        f64::from(input.camera.width) - 1.0,
        f64::from(input.camera.height) - 1.0,
    );
    for label in &mut sequence.labels {
        let b = &mut label.object.bbox;
        let mut edge = |v: f64, grow: f64, limit: f64| (v + grow + noise.sample(&mut rng)).clamp(0.0, limit);
        let (x1, y1) = (edge(b.x1, -dilate_px, width), edge(b.y1, -dilate_px, height));
        let (x2, y2) = (edge(b.x2, dilate_px, width), edge(b.y2, dilate_px, height));
        // Keep at least a pixel of width and height.
        *b = ba2det_geom::Box2d::new(
            x1.min(x2 - 1.0),
            y1.min(y2 - 1.0),
            x2.max(x1 + 1.0),
            y2.max(y1 + 1.0),
        );
    }
    if sequence.frames.len() != input.boxes.len() {
        return Err(format!(
            "{} frames of labels but {} frames of reconstruction input",
            sequence.frames.len(),
            input.boxes.len()
        )
        .into());
    }
    for (boxes, frame) in input.boxes.iter_mut().zip(&sequence.frames) {
        let labels = sequence.labels_in_frame(frame.index);
        if labels.len() != boxes.len() {
            return Err(format!(
                "frame {}: {} labels but {} boxes",
                frame.index,
                labels.len(),
                boxes.len()
            )
            .into());
        }
        *boxes = labels.iter().map(|l| l.object.bbox).collect();
    }
    Ok(())
}

/// Where the reconstructed points lie relative to the hidden ground truth: points per static car (≤ 50 m),
/// their distance to the car's box surface, and the share of points on moving cars flagged dynamic; with
/// `--diag`, every moving track and object.
fn print_point_diagnostics(
    seed: u64,
    reconstruction: &ba2det_geom::Reconstruction,
    sequence: &ba2det_data::kitti::dataset::Sequence,
    labels: &ba2det_pipeline::pseudo::PseudoLabels,
    args: &Args,
) {
    use ba2det_geom::{Box3d, PointStatus, pose::CameraFromCamera};
    use std::collections::{BTreeMap, HashSet};
    let meta = sequence.meta.clone().unwrap_or_default();
    // Static cars: the world box from the frame where the car is nearest; moving cars: a box per frame.
    let mut static_boxes: BTreeMap<i64, (f64, Box3d)> = BTreeMap::new();
    let mut moving_boxes: BTreeMap<(usize, i64), Box3d> = BTreeMap::new();
    for l in &sequence.labels {
        let (Some(b), Some(pose)) = (l.object.box3d(), sequence.pose(l.frame)) else {
            continue;
        };
        let Some(frame) = sequence.frames.iter().position(|f| f.index == l.frame) else {
            continue;
        };
        if meta.is_moving(l.track_id) == Some(true) {
            moving_boxes.insert((frame, l.track_id), b);
            continue;
        }
        if l.object.class.as_str() != "Car" {
            continue;
        }
        let depth = b.bottom_center.coords.norm();
        let world_from_camera: CameraFromCamera = pose.relabel();
        if static_boxes.get(&l.track_id).is_none_or(|(d, _)| depth < *d) {
            static_boxes.insert(l.track_id, (depth, b.transformed(&world_from_camera)));
        }
    }
    let near: Vec<(i64, Box3d)> = static_boxes
        .iter()
        .filter(|(_, (d, _))| *d <= 50.0)
        .map(|(id, (_, b))| (*id, *b))
        .collect();
    let surface_distance = |b: &Box3d, p: &nalgebra::Point3<f64>| {
        let local = ba2det_geom::pose::rotation_about_y(b.yaw).inverse() * (p - b.bottom_center);
        let d = b.dimensions;
        let (hx, hz, hy) = (0.5 * d.length, 0.5 * d.width, 0.5 * d.height);
        let q = nalgebra::Vector3::new(local.x.abs() - hx, (local.y + hy).abs() - hy, local.z.abs() - hz);
        let outside = nalgebra::Vector3::new(q.x.max(0.0), q.y.max(0.0), q.z.max(0.0)).norm();
        outside + q.x.max(q.y).max(q.z).min(0.0).abs()
    };
    let mut per_car = Vec::new();
    let mut distances = Vec::new();
    let mut dynamic_on_static = 0usize;
    for (_, b) in &near {
        let mut n = 0usize;
        for p in &reconstruction.points {
            if b.contains(&p.position_in_world, 0.3) {
                match p.status {
                    PointStatus::Static => {
                        n += 1;
                        distances.push(surface_distance(b, &p.position_in_world));
                    }
                    PointStatus::Dynamic => dynamic_on_static += 1,
                    PointStatus::Ground => {}
                }
            }
        }
        per_car.push(n);
    }
    per_car.sort_unstable();
    distances.sort_by(f64::total_cmp);
    // Moving cars: a point is on one when the ray of most of its observations hits that car's box first.
    let camera = &reconstruction.camera;
    let origin = nalgebra::Point3::from(-camera.offset);
    let hit = |b: &Box3d, ray: &nalgebra::Vector3<f64>| -> Option<f64> {
        let r = ba2det_geom::pose::rotation_about_y(b.yaw).inverse();
        let o = r * (origin - b.bottom_center);
        let d = r * ray;
        let dims = b.dimensions;
        let lo = [-0.5 * dims.length, -dims.height, -0.5 * dims.width];
        let hi = [0.5 * dims.length, 0.0, 0.5 * dims.width];
        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
        for k in 0..3 {
            if d[k].abs() < 1e-12 {
                if o[k] < lo[k] || o[k] > hi[k] {
                    return None;
                }
                continue;
            }
            let (a, c) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
            t0 = t0.max(a.min(c));
            t1 = t1.min(a.max(c));
        }
        (t0 <= t1).then_some(t0)
    };
    let mut on_moving = [0usize; 3];
    let mut moving_static_ids = HashSet::new();
    let mut per_track: BTreeMap<i64, (usize, usize, Vec<f64>, Vec<f64>)> = BTreeMap::new();
    for (i, p) in reconstruction.points.iter().enumerate() {
        let mut votes = 0usize;
        let mut first_track = None;
        for o in &p.observations {
            let ray = camera.ray(&o.pixel);
            let mut nearest: Option<(f64, bool)> = None;
            for l in sequence
                .labels
                .iter()
                .filter(|l| sequence.frames.get(o.frame).is_some_and(|f| f.index == l.frame))
            {
                let Some(b) = l.object.box3d() else { continue };
                if let Some(t) = hit(&b, &ray)
                    && nearest.is_none_or(|(t0, _)| t < t0)
                {
                    nearest = Some((t, moving_boxes.contains_key(&(o.frame, l.track_id))));
                    if o.frame == p.observations[0].frame {
                        first_track = moving_boxes
                            .contains_key(&(o.frame, l.track_id))
                            .then_some(l.track_id);
                    }
                }
            }
            if nearest.is_some_and(|(_, m)| m) {
                votes += 1;
            }
        }
        if 2 * votes > p.observations.len() {
            on_moving[p.status as usize] += 1;
            if p.status == PointStatus::Static {
                moving_static_ids.insert(i);
            }
            if let (Some(o), Some(track)) = (p.observations.first(), first_track) {
                // Depth ratio: triangulated over true depth along the first ray.
                let pose = reconstruction.camera_from_world(o.frame);
                if let (Some(pose), Some(b)) = (pose, moving_boxes.get(&(o.frame, track))) {
                    let q = pose.transform_point(&p.position_in_world);
                    if let Some(t) = hit(b, &camera.ray(&o.pixel)) {
                        let e = per_track
                            .entry(track)
                            .or_insert((0usize, 0usize, Vec::new(), Vec::new()));
                        if p.status == PointStatus::Static {
                            e.0 += 1
                        } else {
                            e.1 += 1
                        }
                        e.2.push((q - origin).norm() / t);
                        e.3.push(
                            reconstruction
                                .ground_plane
                                .map_or(f64::NAN, |g| g.signed_distance(&p.position_in_world)),
                        );
                    }
                }
            }
        }
    }
    let leaked: usize = labels
        .objects
        .iter()
        .filter(|o| o.outcome == ba2det_geom::cluster::ClusterOutcome::Object)
        .map(|o| o.points.iter().filter(|p| moving_static_ids.contains(p)).count())
        .sum();
    if args.diag {
        for (id, (st, dy, mut k, mut hgt)) in per_track {
            k.sort_by(f64::total_cmp);
            hgt.sort_by(f64::total_cmp);
            let m = |v: &[f64], f: f64| {
                v.get(((v.len() as f64 - 1.0) * f) as usize)
                    .copied()
                    .unwrap_or(f64::NAN)
            };
            println!(
                "    moving track {id}: static {st} dynamic {dy}, depth ratio p10/50/90 {:.2}/{:.2}/{:.2}, height p10/50/90 {:.2}/{:.2}/{:.2}",
                m(&k, 0.1),
                m(&k, 0.5),
                m(&k, 0.9),
                m(&hgt, 0.1),
                m(&hgt, 0.5),
                m(&hgt, 0.9)
            );
        }
    }
    if args.diag {
        // Per object: what clustering concluded against the hidden truth.
        let mut world_gt: BTreeMap<i64, Box3d> = BTreeMap::new();
        for l in &sequence.labels {
            if let (Some(b), Some(pose)) = (l.object.box3d(), sequence.pose(l.frame)) {
                let w: CameraFromCamera = pose.relabel();
                world_gt.entry(l.track_id).or_insert(b.transformed(&w));
            }
        }
        for (object, r) in labels.objects.iter().zip(&labels.provenance.objects) {
            let moving = r.label_track_ids.iter().any(|&t| meta.is_moving(t) == Some(true));
            let iou = match (
                r.box_in_world,
                r.label_track_ids.first().and_then(|t| world_gt.get(t)),
            ) {
                (Some(a), Some(b)) if !moving => ba2det_geom::iou::bev_iou(&a, b),
                _ => f64::NAN,
            };
            let depth = r
                .label_track_ids
                .first()
                .and_then(|t| static_boxes.get(t))
                .map_or(f64::NAN, |x| x.0);
            let gt_box = r.label_track_ids.first().and_then(|t| world_gt.get(t));
            let inside = gt_box.map_or(0, |b| {
                reconstruction
                    .points
                    .iter()
                    .filter(|p| p.status == PointStatus::Static && b.contains(&p.position_in_world, 0.3))
                    .count()
            });
            let own = gt_box.map_or(0, |b| {
                object
                    .points
                    .iter()
                    .filter(|&&p| b.contains(&reconstruction.points[p].position_in_world, 0.3))
                    .count()
            });
            print!(
                "    [static in GT box {inside}, cluster {} of which in box {own}] ",
                object.points.len()
            );
            if let (Some(want), Some(b)) = (&args.diag_track, gt_box)
                && r.label_track_ids.iter().any(|t| t.to_string() == *want)
            {
                println!("\n      GT {b:?}\n      fit {:?}", r.box_in_world);
                for &p in &object.points {
                    let q = reconstruction.points[p].position_in_world;
                    let local = ba2det_geom::pose::rotation_about_y(b.yaw).inverse() * (q - b.bottom_center);
                    println!(
                        "      pt {:.2} {:.2} {:.2} in {}",
                        local.x,
                        local.y,
                        local.z,
                        b.contains(&q, 0.3)
                    );
                }
                let index = ba2det_geom::cluster::BoxPointIndex::new(reconstruction);
                let config = ba2det_geom::cluster::ClusterConfig::default();
                println!();
                for at in &object.boxes {
                    let bbox = sequence.labels_in_frame(sequence.frames[at.frame].index)[at.box_index]
                        .object
                        .bbox;
                    let local = ba2det_geom::cluster::cluster_box(
                        reconstruction,
                        &index,
                        *at,
                        &bbox,
                        0.9,
                        &config.local,
                    );
                    let all = index.points_in(*at);
                    let on = |v: &[usize]| {
                        v.iter()
                            .filter(|&&p| b.contains(&reconstruction.points[p].position_in_world, 0.3))
                            .count()
                    };
                    let st = |v: &[usize], s: PointStatus| {
                        v.iter()
                            .filter(|&&p| reconstruction.points[p].status == s)
                            .count()
                    };
                    println!(
                        "      frame {} box {:?}: observed {} (on car {}, static {} ground {} dynamic {}), candidates {} (on car {}), chosen {} (on car {}), fill {:.2}, depth {:.1}",
                        at.frame,
                        [bbox.x1 as i32, bbox.y1 as i32, bbox.x2 as i32, bbox.y2 as i32],
                        all.len(),
                        on(all),
                        st(all, PointStatus::Static),
                        st(all, PointStatus::Ground),
                        st(all, PointStatus::Dynamic),
                        local.candidates.len(),
                        on(&local.candidates),
                        local.points.len(),
                        on(&local.points),
                        local.fill,
                        local.median_depth
                    );
                }
            }
            let frame_boxes = ba2det_pipeline::pseudo::frame_labels(sequence);
            let agreement = r.box_in_world.map(|b| {
                ba2det_geom::boxfit::box_agreement(
                    &b,
                    reconstruction,
                    object
                        .boxes
                        .iter()
                        .map(|x| (x.frame, frame_boxes[x.frame].labels[x.box_index].object.bbox)),
                    &ba2det_geom::boxfit::AgreementConfig::default(),
                )
            });
            let gt_agreement = r.label_track_ids.first().and_then(|t| world_gt.get(t)).map(|b| {
                ba2det_geom::boxfit::box_agreement(
                    b,
                    reconstruction,
                    object
                        .boxes
                        .iter()
                        .map(|x| (x.frame, frame_boxes[x.frame].labels[x.box_index].object.bbox)),
                    &ba2det_geom::boxfit::AgreementConfig::default(),
                )
            });
            print!(
                "2D agreement {:?} (GT box {:?}) ",
                agreement.map(|a| (a.frames, a.median_iou.map(|v| (v * 100.0).round() / 100.0))),
                gt_agreement.map(|a| (a.frames, a.median_iou.map(|v| (v * 100.0).round() / 100.0)))
            );
            println!(
                "    object {:?} moving {moving} nearest {depth:.0} m: {:?} {:?}, {} boxes, {} points, dynamic {:.2}, span {:?}, observed {:?}, BEV IoU {iou:.2}",
                r.label_track_ids,
                r.provenance,
                r.outcome,
                r.boxes,
                r.point_count,
                r.dynamic_fraction,
                r.view_span_deg.map(|v| v.round()),
                r.observed.map(|d| [
                    (d.length * 10.0).round() / 10.0,
                    (d.width * 10.0).round() / 10.0,
                    (d.height * 10.0).round() / 10.0
                ])
            );
        }
    }
    let total_moving: usize = on_moving.iter().sum();
    let q = |v: &[usize], f: f64| {
        v.get(((v.len() as f64 - 1.0) * f).round() as usize)
            .copied()
            .unwrap_or(0)
    };
    println!(
        "  points: {} static cars ≤ 50 m, static points per car p25/median/p75 {}/{}/{}, cars with ≥ 30: {}, \
         median distance to box surface {:.3} m, dynamic points in static cars {dynamic_on_static}",
        near.len(),
        q(&per_car, 0.25),
        q(&per_car, 0.5),
        q(&per_car, 0.75),
        per_car.iter().filter(|&&n| n >= 30).count(),
        distances.get(distances.len() / 2).copied().unwrap_or(f64::NAN)
    );
    println!(
        "  seed {seed} moving cars: {total_moving} points on them, static/ground/dynamic {on_moving:?}, flagged \
         dynamic {:.3}; static points of moving cars inside object clusters: {leaked}",
        on_moving[PointStatus::Dynamic as usize] as f64 / total_moving.max(1) as f64
    );
}

/// Tracks frames `0..=frame` and draws the live tracks of `frame` (red inside boxes, green elsewhere).
fn dump_corners(
    input: &ba2det_pipeline::reconstruct::SequenceInput,
    config: &ba2det_geom::sfm::KltConfig,
    frame: usize,
    path: &std::path::Path,
) -> Result<(), Box<dyn std::error::Error>> {
    use ba2det_geom::sfm::{GrayImage, KltTracker, box_index_of};
    let mut tracker = KltTracker::new(config.clone());
    let mut last = None;
    for (i, p) in input.image_paths.iter().enumerate().take(frame + 1) {
        let img = image::open(p)?.to_luma8();
        let (w, h) = img.dimensions();
        tracker.push_with_boxes(GrayImage::new(w, h, img.as_raw())?, &input.boxes[i])?;
        last = Some(image::open(p)?.to_rgb8());
    }
    let Some(mut rgb) = last else { return Ok(()) };
    let boxes = &input.boxes[frame];
    let (mut inside, mut total) = (0usize, 0usize);
    for (_, px) in tracker.live() {
        let in_box = box_index_of(boxes, &px).is_some();
        inside += usize::from(in_box);
        total += 1;
        let color = if in_box {
            image::Rgb([255, 0, 0])
        } else {
            image::Rgb([0, 255, 0])
        };
        for (dx, dy) in [(0i64, 0i64), (1, 0), (-1, 0), (0, 1), (0, -1)] {
            let (x, y) = (px.x.round() as i64 + dx, px.y.round() as i64 + dy);
            if x >= 0 && y >= 0 && (x as u32) < rgb.width() && (y as u32) < rgb.height() {
                rgb.put_pixel(x as u32, y as u32, color);
            }
        }
    }
    println!(
        "  frame {frame}: {total} live tracks, {inside} in boxes -> {}",
        path.display()
    );
    rgb.save(path)?;
    Ok(())
}
