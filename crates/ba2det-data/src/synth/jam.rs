//! The traffic-jam scene's motion: the ego car's stop-and-go profile and bumper-to-bumper queues in all lanes.
//!
//! Every queue follows a stop-and-go [`Timeline`]: the same-direction queues (the ego lane ahead of the ego car,
//! and the lane to its left) follow the ego car's own profile, each vehicle `lag` seconds earlier or later
//! (|lag| ≤ [`MAX_LAG`]); the two oncoming lanes follow slow profiles of their own. Because every ramp's
//! acceleration is bounded by `a` (see [`timeline`](super::timeline)), a same-direction vehicle's speed differs
//! from the ego car's by at most `a·|lag|` ≤ 2 m/s² × 0.8 s, plus the speed difference between lanes on curves.
//! Consecutive vehicles in a queue keep a gap at rest of [`GAP`]; where the follower runs ahead of its leader in
//! time, the gap is widened by what the follower can gain (`top speed × lag difference`), so vehicles never meet.

use ba2det_geom::Dimensions;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::config::SynthConfig;
use super::road::LANE;
use super::scene::{EGO_LANE, Ego, Motion, Vehicle, add_parked, in_window, push_vehicle};
use super::timeline::{StopAndGo, Timeline};
use super::vehicle::{sample_class, sample_class_weighted, sample_dimensions};

/// The ego car's speed profile: 3–7 m/s between stops (at most 8), peak accelerations 1.2–2 m/s²,
/// standstills of 1–4 s, a quarter of the slow-downs ending in a crawl instead.
const EGO_PROFILE: StopAndGo = StopAndGo {
    cruise: (3.0, 7.0),
    top: 8.0,
    accel: (1.2, 2.0),
    stop: (1.0, 4.0),
    hold: (0.5, 3.0),
    crawl: 0.25,
};
/// The oncoming queues' profile: 0.8–2.5 m/s (at most 3), gentle ramps, long stops.
const ONCOMING_PROFILE: StopAndGo = StopAndGo {
    cruise: (0.8, 2.5),
    top: 3.0,
    accel: (0.4, 1.0),
    stop: (1.0, 5.0),
    hold: (0.5, 3.0),
    crawl: 0.3,
};
/// Largest time offset of a same-direction vehicle from the ego profile, s: with the ego profile's peak
/// acceleration of 2 m/s², speeds within 1.6 m/s of the ego car's (plus ≤ 0.3 m/s between lanes on curves).
pub(crate) const MAX_LAG: f64 = 0.8;
/// Largest time offset of an oncoming vehicle from its lane's profile, s.
const MAX_LAG_ONCOMING: f64 = 3.0;
/// Change of the lag from one vehicle to the one in front of it, s (positive on average: the front moves first).
const LAG_STEP: (f64, f64) = (-0.2, 0.4);
/// Bumper-to-bumper gap between queued vehicles at rest, m.
pub(crate) const GAP: (f64, f64) = (1.2, 4.0);
/// Distance from the camera to the ego car's front bumper, m.
const EGO_FRONT: f64 = 1.9;
/// Share of the parking strips taken by parked vehicles (at the right kerb along the ego car's path, elsewhere).
const PARKED_DENSITY: (f64, f64) = (0.6, 0.3);
/// Van and truck shares of the vehicles parked at the right kerb along the ego car's path (delivery vans);
/// elsewhere the urban mix.
const PARKED_BIG_SHARE: (f64, f64) = (0.3, 0.1);
/// Range of positions relative to the ego car (m along the road at frame 0) in which the adjacent queues (the ego
/// lane ahead and the lane to the left) hold mostly vans and trucks.
const NEAR: (f64, f64) = (-12.0, 25.0);
/// Van and truck shares of the adjacent queues near the camera.
const BIG_SHARE_NEAR: (f64, f64) = (0.35, 0.25);
/// Van and truck shares away from the camera.
const BIG_SHARE: (f64, f64) = (0.18, 0.1);

/// The ego car's stop-and-go profile: a standstill of 1.5–3.5 s (at most a third of the sequence) starting
/// 20–50 % into the sequence, random go and stop phases around it.
pub(crate) fn ego_timeline(rng: &mut ChaCha8Rng, config: &SynthConfig) -> Timeline {
    let duration = config.frames as f64 / config.fps;
    let stop_at = duration * rng.random_range(0.2..0.5);
    let stop_for = rng.random_range(1.5..3.5f64).min(duration / 3.0);
    EGO_PROFILE.timeline(rng, -40.0, duration + 40.0, stop_at, stop_for)
}

/// One lane of queued traffic.
struct Lane {
    lateral: f64,
    reversed: bool,
    profile: usize,
    top: f64,
    max_lag: f64,
    /// Whether vans and trucks crowd it near the camera.
    adjacent: bool,
}

/// Reflects `x` into `[-m, m]`.
fn reflect(x: f64, m: f64) -> f64 {
    if x > m {
        2.0 * m - x
    } else if x < -m {
        -2.0 * m - x
    } else {
        x
    }
}

/// Parked vehicles at both kerbs, then the queues: the ego lane ahead of the ego car and the lane to its left
/// following the ego profile (`profiles[0]`), and the two oncoming lanes, each with a slow profile appended to
/// `profiles`. Vehicles that are never near the view are dropped.
pub(crate) fn build_vehicles(
    ego: &Ego,
    rng: &mut ChaCha8Rng,
    config: &SynthConfig,
    profiles: &mut Vec<Timeline>,
    s_lo: f64,
    s_hi: f64,
) -> Vec<Vehicle> {
    let mut vehicles = Vec::new();
    let frames = ego.s.len();
    let duration = frames as f64 / config.fps;
    let s_end = ego.s.last().copied().unwrap_or(0.0);
    // Along the ego car's path the right kerb is lined with parked cars and delivery vans.
    let beside = move |side: f64, s: f64| side > 0.0 && (-10.0..s_end + 30.0).contains(&s);
    add_parked(
        &mut vehicles,
        rng,
        s_lo,
        s_hi,
        &|side, s| {
            if beside(side, s) {
                PARKED_DENSITY.0
            } else {
                PARKED_DENSITY.1
            }
        },
        &|rng, side, s| {
            if beside(side, s) {
                sample_class_weighted(rng, PARKED_BIG_SHARE.0, PARKED_BIG_SHARE.1)
            } else {
                sample_class(rng, false)
            }
        },
    );
    let same = |lateral: f64, adjacent: bool| Lane {
        lateral,
        reversed: false,
        profile: 0,
        top: EGO_PROFILE.top,
        max_lag: MAX_LAG,
        adjacent,
    };
    let mut lanes = vec![same(EGO_LANE, true), same(0.5 * LANE, true)];
    for lateral in [-0.5 * LANE, -1.5 * LANE] {
        let stop_at = rng.random_range(-0.2..0.8) * duration;
        let stop_for = rng.random_range(1.0..5.0);
        profiles.push(ONCOMING_PROFILE.timeline(rng, -40.0, duration + 40.0, stop_at, stop_for));
        lanes.push(Lane {
            lateral,
            reversed: true,
            profile: profiles.len() - 1,
            top: ONCOMING_PROFILE.top,
            max_lag: MAX_LAG_ONCOMING,
            adjacent: false,
        });
    }
    for lane in &lanes {
        let Some(profile) = profiles.get(lane.profile) else {
            continue;
        };
        let dir = if lane.reversed { -1.0 } else { 1.0 };
        let at = |s0: f64, lag: f64, i: usize| s0 + dir * profile.s_at(i as f64 / config.fps + lag);
        // The queue, from its lowest arc length up; `prev` = (front or rear bumper s, lag) of the vehicle below.
        // The ego lane starts at the ego car's front bumper (lag 0); the others well behind the camera.
        let (mut prev_end, mut prev_lag, s_max) = if lane.reversed {
            let driven = profile.s_at(duration + lane.max_lag) - profile.s_at(-lane.max_lag);
            (
                -35.0,
                rng.random_range(-lane.max_lag..lane.max_lag),
                s_end + config.view_distance + driven + 15.0,
            )
        } else if lane.lateral == EGO_LANE {
            (EGO_FRONT, 0.0, config.view_distance + 15.0)
        } else {
            (
                -35.0,
                rng.random_range(-lane.max_lag..lane.max_lag),
                config.view_distance + 15.0,
            )
        };
        while prev_end < s_max {
            // In a queue the vehicle in front moves first: the lag grows towards the front.
            let lag = reflect(
                prev_lag + dir * rng.random_range(LAG_STEP.0..LAG_STEP.1),
                lane.max_lag,
            );
            let (follower, leader) = if lane.reversed {
                (lag, prev_lag)
            } else {
                (prev_lag, lag)
            };
            let catch_up = lane.top * (follower - leader).max(0.0);
            let gap = rng.random_range(GAP.0..GAP.1) + catch_up;
            let rear = prev_end + gap;
            let (van, truck) = if lane.adjacent && (NEAR.0..NEAR.1).contains(&rear) {
                BIG_SHARE_NEAR
            } else {
                BIG_SHARE
            };
            let class = sample_class_weighted(rng, van, truck);
            let dims: Dimensions = sample_dimensions(rng, &class);
            let s0 = prev_end + gap + 0.5 * dims.length;
            prev_end = s0 + 0.5 * dims.length;
            prev_lag = lag;
            let visible = (0..frames).any(|i| in_window(ego, i, at(s0, lag, i), config.view_distance));
            if !visible {
                continue;
            }
            let first = at(s0, lag, 0);
            let moving = (0..frames).any(|i| (at(s0, lag, i) - first).abs() > 1e-3);
            let motion = Motion::Queue {
                profile: lane.profile,
                lag,
                s0,
                lateral: lane.lateral,
                reversed: lane.reversed,
                moving,
            };
            push_vehicle(&mut vehicles, rng, class, dims, motion);
        }
    }
    vehicles
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use crate::synth::{SceneKind, SequenceGenerator, SynthConfig, generate_dataset};

    fn jam(seed: u64, frames: usize, scale: f64) -> SynthConfig {
        SynthConfig {
            seed,
            scene: SceneKind::TrafficJam,
            frames,
            scale,
            ..SynthConfig::default()
        }
    }

    /// Per frame step: the ego speed (m/s, along its heading) and its heading in the world frame.
    fn ego_steps(g: &SequenceGenerator, fps: f64) -> Vec<(f64, Vector3<f64>)> {
        (1..g.frames())
            .map(|i| {
                let (a, b) = (g.world_from_camera(i - 1), g.world_from_camera(i));
                let forward = b.isometry().rotation * Vector3::z();
                ((b.translation() - a.translation()).dot(&forward) * fps, forward)
            })
            .collect()
    }

    #[test]
    fn the_ego_car_stops_and_goes_between_0_and_8_m_per_s() {
        for seed in 1..=5 {
            let g = SequenceGenerator::new(&jam(seed, 100, 0.25), 0).unwrap();
            let speeds: Vec<f64> = ego_steps(&g, 10.0).iter().map(|s| s.0).collect();
            let (lo, hi) = speeds
                .iter()
                .fold((f64::MAX, f64::MIN), |(l, h), &v| (l.min(v), h.max(v)));
            // The longest run of frames without any ego-motion.
            let (mut run, mut longest) = (0, 0);
            for &v in &speeds {
                run = if v.abs() < 1e-9 { run + 1 } else { 0 };
                longest = longest.max(run);
            }
            println!("seed {seed}: ego speed {lo:.2}–{hi:.2} m/s, longest standstill {longest} frames");
            assert!(lo >= -1e-9 && hi <= 8.0 + 1e-6, "seed {seed}: {lo}–{hi} m/s");
            assert!(hi > 2.0, "seed {seed}: the ego car hardly moves ({hi} m/s)");
            assert!(longest >= 10, "seed {seed}: longest standstill {longest} frames");
            let path = (g.world_from_camera(99).translation() - g.world_from_camera(0).translation()).norm();
            assert!(path > 10.0, "seed {seed}: path {path} m");
        }
    }

    #[test]
    fn queued_traffic_moves_with_the_ego_car_and_the_oncoming_queues_crawl() {
        let fps = 10.0;
        for seed in 1..=5 {
            let g = SequenceGenerator::new(&jam(seed, 100, 0.25), 0).unwrap();
            let ego = ego_steps(&g, fps);
            let tracks = g.tracks();
            // Per track: whether it drives the ego car's way (its heading at frame 0 against the camera's).
            let same: Vec<bool> = tracks
                .iter()
                .map(|t| {
                    let b = g.box_in_world(t.track_id, 0).unwrap();
                    Vector3::new(b.yaw.cos(), 0.0, -b.yaw.sin()).dot(&ego[0].1) > 0.0
                })
                .collect();
            let (mut worst_rel, mut worst_oncoming) = (0.0f64, 0.0f64);
            for t in tracks.iter().filter(|t| t.moving) {
                // Speeds along each one's own heading (the road may bend between the camera and a vehicle).
                for (i, &(v_ego, _)) in ego.iter().enumerate() {
                    let (a, b) = (
                        g.box_in_world(t.track_id, i).unwrap(),
                        g.box_in_world(t.track_id, i + 1).unwrap(),
                    );
                    let heading = Vector3::new(b.yaw.cos(), 0.0, -b.yaw.sin());
                    let v = (b.bottom_center - a.bottom_center).dot(&heading) * fps;
                    assert!(
                        v >= -1e-9,
                        "seed {seed} track {}: reversing at {v} m/s",
                        t.track_id
                    );
                    if same[t.track_id as usize] {
                        worst_rel = worst_rel.max((v - v_ego).abs());
                    } else {
                        worst_oncoming = worst_oncoming.max(v);
                    }
                }
            }
            // What the camera sees, every 10th frame: labelled vehicles with the ego car, oncoming, parked.
            let mut seen = [0usize; 3];
            for i in (0..100).step_by(10) {
                for o in g.render_frame(i).unwrap().objects {
                    let k = o.track_id as usize;
                    seen[if !tracks[k].moving {
                        2
                    } else if same[k] {
                        0
                    } else {
                        1
                    }] += 1;
                }
            }
            let total = seen.iter().sum::<usize>().max(1) as f64;
            println!(
                "seed {seed}: labels {:.0} % with the ego car (worst relative speed {worst_rel:.2} m/s), \
                 {:.0} % oncoming (fastest {worst_oncoming:.2} m/s), {:.0} % parked",
                100.0 * seen[0] as f64 / total,
                100.0 * seen[1] as f64 / total,
                100.0 * seen[2] as f64 / total
            );
            assert!(worst_rel <= 2.0, "seed {seed}: relative speed {worst_rel} m/s");
            assert!(
                worst_oncoming <= 3.0 + 1e-6,
                "seed {seed}: oncoming at {worst_oncoming} m/s"
            );
            // Most of the moving vehicles seen move with the ego car, more than are parked; some are parked. The
            // oncoming queues are there, though the queue to the left may hide them.
            assert!(
                seen[0] > seen[1] && seen[0] > seen[2] && seen[2] > 0,
                "seed {seed}: labels with the ego car, oncoming, parked: {seen:?}"
            );
            let oncoming = tracks
                .iter()
                .filter(|t| t.moving && !same[t.track_id as usize])
                .count();
            assert!(oncoming > 10, "seed {seed}: {oncoming} oncoming vehicles");
        }
    }

    #[test]
    fn the_2d_boxes_cover_at_least_40_percent_of_the_frame() {
        let mut means = Vec::new();
        for seed in 1..=3 {
            let g = SequenceGenerator::new(&jam(seed, 100, 0.25), 0).unwrap();
            let picks: Vec<usize> = (0..100).step_by(10).collect();
            let mean = picks
                .iter()
                .map(|&i| g.render_frame(i).unwrap().box_coverage())
                .sum::<f64>()
                / picks.len() as f64;
            println!(
                "seed {seed}: 2D boxes cover {:.1} % of the frame on average",
                100.0 * mean
            );
            means.push(mean);
        }
        assert!(means.iter().all(|&m| m >= 0.4), "coverage {means:?}");
    }

    #[test]
    fn queued_vehicles_never_overlap_in_3d() {
        let g = SequenceGenerator::new(&jam(2, 100, 0.25), 0).unwrap();
        let tracks = g.tracks();
        assert!(tracks.len() > 40, "{} tracks", tracks.len());
        crate::synth::tests::assert_no_overlap_in_3d(&g, (0..100).step_by(9));
    }

    #[test]
    fn the_traffic_jam_writes_identical_bytes_for_the_same_seed() {
        let config = jam(4, 4, 0.25);
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let summary = generate_dataset(&config, a.path(), &mut |_| {}).unwrap();
        generate_dataset(&config, b.path(), &mut |_| {}).unwrap();
        let files = |root: &std::path::Path| -> Vec<(String, Vec<u8>)> {
            let mut out = Vec::new();
            for folder in ["image_02/0000", "label_02", "calib", "poses", "meta", ""] {
                let dir = root.join(folder);
                let mut names: Vec<_> = std::fs::read_dir(&dir)
                    .unwrap()
                    .map(|e| e.unwrap().path())
                    .filter(|p| p.is_file())
                    .collect();
                names.sort();
                for p in names {
                    out.push((
                        p.strip_prefix(root).unwrap().display().to_string(),
                        std::fs::read(&p).unwrap(),
                    ));
                }
            }
            out
        };
        let (fa, fb) = (files(a.path()), files(b.path()));
        assert_eq!(fa.len(), 4 + 4 + 1);
        assert!(fa == fb, "the same config wrote different files");
        let written: SynthConfig =
            serde_json::from_slice(&std::fs::read(a.path().join("synth.json")).unwrap()).unwrap();
        assert_eq!(written, config);
        // Labels and meta as in the urban scene: every labelled track is in meta, most of them moving.
        let seq = crate::kitti::TrackingDataset::open(a.path())
            .unwrap()
            .load_sequence("0000")
            .unwrap();
        assert_eq!(seq.labels.len(), summary.sequences[0].labels);
        let meta = seq.meta.unwrap();
        assert!(seq.labels.iter().all(|l| meta.is_moving(l.track_id).is_some()));
        assert!(
            summary.sequences[0].moving_tracks * 2 > summary.sequences[0].tracks,
            "{summary:?}"
        );
        // Another seed, another jam.
        let c = tempfile::tempdir().unwrap();
        generate_dataset(&jam(5, 4, 0.25), c.path(), &mut |_| {}).unwrap();
        assert_ne!(files(c.path()), fa);
    }
}
