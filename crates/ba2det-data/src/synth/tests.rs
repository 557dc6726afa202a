//! Ground-truth checks of the generator against its own id buffer, and determinism of the written files.

use std::collections::BTreeMap;
use std::path::Path;

use ba2det_geom::iou::bev_intersection;

use super::*;
use crate::kitti::TrackingDataset;

fn small(frames: usize) -> SynthConfig {
    SynthConfig {
        frames,
        scale: 0.5,
        ..SynthConfig::default()
    }
}

/// Extent `(count, x1, y1, x2, y2)` of every id in the id buffer.
fn extents(frame: &RenderedFrame) -> BTreeMap<u32, (u32, u32, u32, u32, u32)> {
    let w = frame.image.width();
    let mut out = BTreeMap::new();
    for (i, &id) in frame.object_ids.iter().enumerate() {
        if id == 0 {
            continue;
        }
        let (x, y) = (i as u32 % w, i as u32 / w);
        let e = out.entry(id).or_insert((0, u32::MAX, u32::MAX, 0, 0));
        e.0 += 1;
        e.1 = e.1.min(x);
        e.2 = e.2.min(y);
        e.3 = e.3.max(x);
        e.4 = e.4.max(y);
    }
    out
}

#[test]
fn every_2d_box_bounds_exactly_the_visible_pixels_of_its_object() {
    let config = small(40);
    let g = SequenceGenerator::new(&config, 0).unwrap();
    let mut checked = 0;
    for i in [0, 13, 27, 39] {
        let f = g.render_frame(i).unwrap();
        let ext = extents(&f);
        for o in &f.objects {
            let (count, x1, y1, x2, y2) = ext[&(o.track_id as u32 + 1)];
            assert_eq!(o.visible_pixels, count, "frame {i} track {}", o.track_id);
            let expected = ba2det_geom::Box2d::new(x1 as f64, y1 as f64, x2 as f64, y2 as f64);
            assert_eq!(o.box2d, expected, "frame {i} track {}", o.track_id);
            checked += 1;
        }
        // Every object with enough visible pixels has a label; hidden ones have none.
        // A sliver one pixel wide or tall has none either (its box would have zero area).
        for (&id, &(count, x1, y1, x2, y2)) in &ext {
            let labelled = f.objects.iter().any(|o| o.track_id == id as i64 - 1);
            assert_eq!(
                labelled,
                count >= config.min_visible_pixels && x1 != x2 && y1 != y2,
                "frame {i} id {id}: {count} pixels"
            );
        }
    }
    assert!(checked > 40, "only {checked} labels checked");
}

#[test]
fn projected_3d_boxes_contain_the_visible_boxes() {
    let g = SequenceGenerator::new(&small(30), 0).unwrap();
    let cam = *g.camera();
    for i in [0, 15, 29] {
        let f = g.render_frame(i).unwrap();
        for o in &f.objects {
            let p = o.box3d.project_to_image(&cam).unwrap();
            let b = o.box2d;
            let ok = p.x1 <= b.x1 + 1.0 && p.y1 <= b.y1 + 1.0 && p.x2 >= b.x2 - 1.0 && p.y2 >= b.y2 - 1.0;
            assert!(
                ok,
                "frame {i} track {}: projected {p:?} does not contain visible {b:?}",
                o.track_id
            );
            // Tight as well: the visible box of an unoccluded, untruncated object fills most of the projection.
            if o.occlusion == 0 && o.truncation == 0.0 && b.height() > 20.0 {
                assert!(
                    b.iou(&p) > 0.6,
                    "frame {i} track {}: visible {b:?} vs projected {p:?}",
                    o.track_id
                );
            }
        }
    }
}

#[test]
fn vehicles_never_overlap_in_3d() {
    let g = SequenceGenerator::new(&small(60), 0).unwrap();
    let tracks = g.tracks();
    assert!(
        tracks.len() > 20 && tracks.iter().any(|t| t.moving),
        "{} tracks",
        tracks.len()
    );
    assert_no_overlap_in_3d(&g, [0, 20, 40, 59]);
}

/// Asserts that no two of `g`'s tracks overlap in the bird's-eye view in any of `frames`.
pub(super) fn assert_no_overlap_in_3d(g: &SequenceGenerator, frames: impl IntoIterator<Item = usize>) {
    let tracks = g.tracks();
    for i in frames {
        let boxes: Vec<_> = tracks
            .iter()
            .map(|t| g.box_in_world(t.track_id, i).unwrap())
            .collect();
        for a in 0..boxes.len() {
            for b in a + 1..boxes.len() {
                let overlap = bev_intersection(&boxes[a], &boxes[b]);
                assert!(
                    overlap < 1e-9,
                    "frame {i}: tracks {a} and {b} overlap by {overlap} m²"
                );
            }
        }
    }
}

#[test]
fn occlusion_levels_and_truncation_are_consistent() {
    let g = SequenceGenerator::new(&small(40), 0).unwrap();
    let mut levels = [0usize; 3];
    let mut truncated = 0;
    for i in (0..40).step_by(8) {
        for o in &g.render_frame(i).unwrap().objects {
            assert!(
                o.visible_pixels <= o.unoccluded_pixels,
                "track {}: {o:?}",
                o.track_id
            );
            assert_eq!(
                o.occlusion,
                occlusion_level(o.visible_pixels, o.unoccluded_pixels)
            );
            assert!((0.0..=1.0).contains(&o.truncation));
            levels[o.occlusion as usize] += 1;
            if o.truncation > 0.0 {
                truncated += 1;
                // The projection of a truncated box reaches the image border.
                let (w, h) = (g.camera().width as f64 - 1.0, g.camera().height as f64 - 1.0);
                let b = o.box3d.project_to_image(g.camera()).unwrap();
                assert!(
                    b.x1 <= 0.0 || b.y1 <= 0.0 || b.x2 >= w || b.y2 >= h,
                    "{o:?} projects to {b:?}"
                );
            }
        }
    }
    assert!(levels.iter().all(|&n| n > 0), "occlusion levels seen: {levels:?}");
    assert!(truncated > 0, "no truncated object");
}

#[test]
fn rendering_does_not_depend_on_the_thread_count() {
    let g = SequenceGenerator::new(&small(5), 0).unwrap();
    let many = g.render_frame(3).unwrap();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| g.render_frame(3).unwrap());
    assert_eq!(many.image.as_raw(), one.image.as_raw());
    assert_eq!(many.object_ids, one.object_ids);
    assert_eq!(many.objects, one.objects);
}

/// Every file of a dataset (PNG frames, labels, calibration, poses, meta) has the same bytes on 1 and on 2
/// threads.
#[test]
fn a_whole_dataset_has_the_same_bytes_on_one_and_on_two_threads() {
    let config = SynthConfig {
        sequences: 2,
        frames: 3,
        scale: 0.25,
        ..SynthConfig::default()
    };
    let hash_on = |threads: usize| {
        let dir = tempfile::tempdir().unwrap();
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| generate_dataset(&config, dir.path(), &mut |_| {}))
            .unwrap();
        tree_hash(dir.path())
    };
    let (one, two) = (hash_on(1), hash_on(2));
    assert!(one.0 > 10, "{one:?}");
    assert_eq!(one, two);
}

#[test]
fn the_stop_sequence_stands_still_while_traffic_moves() {
    let config = SynthConfig {
        sequences: 0,
        stop_sequence: true,
        ..small(60)
    };
    let g = SequenceGenerator::new(&config, 0).unwrap();
    let (a, b) = (g.world_from_camera(30), g.world_from_camera(35));
    assert!(
        (a.translation() - b.translation()).norm() == 0.0,
        "ego moved {}",
        (a.translation() - b.translation()).norm()
    );
    let (start, end) = (g.world_from_camera(0), g.world_from_camera(59));
    assert!((end.translation() - start.translation()).norm() > 10.0);
    let mover = g.tracks().into_iter().find(|t| t.moving).unwrap();
    let (p, q) = (
        g.box_in_world(mover.track_id, 30).unwrap(),
        g.box_in_world(mover.track_id, 35).unwrap(),
    );
    assert!(
        (p.bottom_center - q.bottom_center).norm() > 0.0
            || mover.class == crate::kitti::ObjectClass::DontCare
    );
}

#[test]
fn camera_height_and_intrinsics_follow_the_config() {
    let g = SequenceGenerator::new(
        &SynthConfig {
            scale: 0.5,
            frames: 2,
            ..SynthConfig::default()
        },
        0,
    )
    .unwrap();
    let cam = g.camera();
    assert_eq!((cam.width, cam.height), (621, 188));
    assert!((cam.intrinsics.fx - KITTI_FOCAL * 0.5).abs() < 1e-9);
    // Ground truth cars stand on the road: 1.65 m below the camera.
    let f = g.render_frame(0).unwrap();
    for o in &f.objects {
        assert!((o.box3d.bottom_center.y - 1.65).abs() < 1e-9, "{:?}", o.box3d);
    }
}

fn read_tree(root: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(root).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

#[test]
fn the_same_seed_writes_identical_bytes_that_the_kitti_reader_parses() {
    let config = SynthConfig {
        frames: 4,
        scale: 0.25,
        stop_sequence: true,
        ..SynthConfig::default()
    };
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let mut calls = 0;
    let summary = generate_dataset(&config, a.path(), &mut |_| calls += 1).unwrap();
    generate_dataset(&config, b.path(), &mut |_| {}).unwrap();
    assert_eq!(summary.frames, 8);
    assert!(calls >= 2);
    let (ta, tb) = (read_tree(a.path()), read_tree(b.path()));
    assert_eq!(ta.keys().collect::<Vec<_>>(), tb.keys().collect::<Vec<_>>());
    for (k, v) in &ta {
        assert!(v == &tb[k], "{k} differs");
    }
    assert!(
        ta.contains_key("synth.json") && ta.contains_key("image_02/0001/000003.png"),
        "{:?}",
        ta.keys()
    );

    // A different seed gives different images.
    let c = tempfile::tempdir().unwrap();
    generate_dataset(
        &SynthConfig {
            seed: 2,
            ..config.clone()
        },
        c.path(),
        &mut |_| {},
    )
    .unwrap();
    assert_ne!(
        std::fs::read(c.path().join("image_02/0000/000000.png")).unwrap(),
        ta["image_02/0000/000000.png"]
    );

    // The project's KITTI reader parses it, with the labels and poses the generator made.
    let dataset = TrackingDataset::open(a.path()).unwrap();
    assert_eq!(
        dataset.sequence_names(),
        vec!["0000".to_string(), "0001".to_string()]
    );
    let seq = dataset.load_sequence("0000").unwrap();
    assert_eq!(seq.frames.len(), 4);
    assert_eq!(seq.labels.len(), summary.sequences[0].labels);
    assert_eq!(seq.poses.as_ref().map(|p| p.len()), Some(4));
    assert_eq!(seq.camera.width, 311);
    let meta = seq.meta.clone().unwrap();
    for l in &seq.labels {
        assert!(
            meta.is_moving(l.track_id).is_some(),
            "track {} missing from meta",
            l.track_id
        );
    }
    let g = SequenceGenerator::new(&config, 0).unwrap();
    let f = g.render_frame(2).unwrap();
    let read: Vec<_> = seq.labels_in_frame(2);
    assert_eq!(read.len(), f.objects.len());
    for (r, o) in read.iter().zip(&f.objects) {
        assert_eq!(r.track_id, o.track_id);
        assert!((r.object.location - o.box3d.bottom_center).norm() < 1e-5);
        assert!((r.object.bbox.x1 - o.box2d.x1).abs() < 1e-5);
    }

    // Writing again into the same folder with fewer frames leaves no stale frames.
    generate_dataset(
        &SynthConfig {
            frames: 2,
            stop_sequence: false,
            ..config.clone()
        },
        a.path(),
        &mut |_| {},
    )
    .unwrap();
    assert!(!a.path().join("image_02/0000/000003.png").exists());
    assert!(!a.path().join("image_02/0001").exists());

    // A non-empty folder that is not a synthetic dataset is refused.
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("precious.txt"), b"keep").unwrap();
    let err = generate_dataset(&config, d.path(), &mut |_| {}).unwrap_err();
    assert!(err.to_string().contains("synth.json"), "{err}");
}

#[test]
fn the_overview_shows_frames_and_a_birds_eye_view() {
    let g = SequenceGenerator::new(
        &SynthConfig {
            frames: 6,
            scale: 0.25,
            ..SynthConfig::default()
        },
        0,
    )
    .unwrap();
    let img = overview_image(&g, &[0, 5]).unwrap();
    assert_eq!(img.height(), 2 * g.camera().height);
    assert!(img.width() > g.camera().width);
}

#[test]
fn render_and_open_writes_the_asked_dataset_and_opens_it() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = render_and_open(dir.path(), 3, 2, 2, 0.25).unwrap();
    assert_eq!(
        dataset.sequence_names(),
        vec!["0000".to_string(), "0001".to_string()]
    );
    let seq = dataset.load_sequence("0001").unwrap();
    assert_eq!((seq.frames.len(), seq.camera.width), (2, 311));
    let written: SynthConfig =
        serde_json::from_slice(&std::fs::read(dir.path().join("synth.json")).unwrap()).unwrap();
    let expected = SynthConfig {
        seed: 3,
        sequences: 2,
        frames: 2,
        scale: 0.25,
        ..SynthConfig::default()
    };
    assert_eq!(written, expected);
    let err = render_and_open(&dir.path().join("bad"), 1, 1, 1, 0.0).unwrap_err();
    assert!(err.to_string().contains("scale"), "{err}");
}

/// FNV-1a (64 bit) over every file of a dataset but `synth.json`, in path order: each path, a newline, then the
/// file's bytes.
fn tree_hash(root: &Path) -> (usize, u64) {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    let tree = read_tree(root);
    let mut n = 0;
    for (path, bytes) in tree.iter().filter(|(p, _)| p.as_str() != "synth.json") {
        eat(path.as_bytes());
        eat(b"\n");
        eat(bytes);
        n += 1;
    }
    (n, h)
}

/// The urban scene writes the same bytes as before the scene choice existed (a `synth.json` without `scene`
/// still reads as urban).
///
/// Golden value made with the generator of commit dc86e44 (before `SynthConfig::scene`):
/// `ba2det-cli synth --out G --frames 3 --scale 0.25 --seed 5 --stop-sequence --no-overview`, then FNV-1a 64
/// over the sorted files except `synth.json` (path, `\n`, bytes), in Python:
/// `h = 0xcbf29ce484222325; for x in data: h = ((h ^ x) * 0x100000001b3) % 2**64`.
#[test]
fn the_urban_scene_writes_the_same_bytes_as_before_scenes_existed() {
    let old_json = r#"{"seed":5,"sequences":1,"frames":3,"scale":0.25,"fps":10.0,"stop_sequence":true,
        "camera_height":1.65,"min_speed":8.0,"max_speed":15.0,"max_curvature":0.011111111111111112,
        "parked_density":0.65,"traffic_gap":35.0,"view_distance":150.0,"noise_sigma":2.0,"min_visible_pixels":10}"#;
    let config: SynthConfig = serde_json::from_str(old_json).unwrap();
    assert_eq!(config.scene, SceneKind::Urban);
    let dir = tempfile::tempdir().unwrap();
    generate_dataset(&config, dir.path(), &mut |_| {}).unwrap();
    let (files, hash) = tree_hash(dir.path());
    assert_eq!(files, 14);
    assert_eq!(hash, 0x38e6_3b78_ba72_27d3, "urban output changed: {hash:#018x}");
}

/// The case of issue 23: seed 9101, sequence 0000, frame 21 showed a car as one row of pixels and was labelled
/// with the zero-height box [333, 174, 345, 174], which no label file may hold.
#[test]
fn a_one_pixel_sliver_is_not_labelled_with_a_zero_area_box() {
    let config = SynthConfig {
        seed: 9101,
        ..SynthConfig::default()
    };
    let frame = SequenceGenerator::new(&config, 0)
        .unwrap()
        .render_frame(21)
        .unwrap();
    for o in &frame.objects {
        assert!(
            o.box2d.x2 > o.box2d.x1 && o.box2d.y2 > o.box2d.y1,
            "track {}: box {:?}",
            o.track_id,
            o.box2d
        );
    }
    let slivers: Vec<_> = extents(&frame)
        .into_iter()
        .filter(|(_, (count, x1, y1, x2, y2))| *count >= config.min_visible_pixels && (x1 == x2 || y1 == y2))
        .collect();
    assert!(
        !slivers.is_empty(),
        "the frame no longer shows the sliver this test is about"
    );
}
