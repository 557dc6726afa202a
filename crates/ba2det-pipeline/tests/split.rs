//! A sequence with a run of blank frames and a hard cut (the video jumps to another street) is reconstructed in
//! segments, each typed with why it ends, and the driver writes every segment without panicking.

use ba2det_data::synth::{SequenceGenerator, SynthConfig, SynthError};
use ba2det_geom::sfm::{
    GrayImage, PoseMode, SequentialSfm, SfmConfig, SfmOutcome, SfmResult, SkipReason, SplitReason,
};
use image::DynamicImage;

/// Grayscale frames and their 2D boxes.
type Frames = Vec<(Vec<u8>, Vec<ba2det_geom::Box2d>)>;

/// Frames of synthetic sequence `seed`, frames `range`, and the image size.
fn frames(seed: u64, range: std::ops::Range<usize>) -> Result<(Frames, (u32, u32)), SynthError> {
    let config = SynthConfig {
        seed,
        frames: range.end,
        sequences: 1,
        ..SynthConfig::default()
    };
    let generator = SequenceGenerator::new(&config, 0)?;
    let camera = *generator.camera();
    let mut out = Vec::new();
    for i in range {
        let frame = generator.render_frame(i)?;
        let gray = DynamicImage::ImageRgb8(frame.image).to_luma8().into_raw();
        out.push((gray, frame.objects.iter().map(|o| o.box2d).collect()));
    }
    Ok((out, (camera.width, camera.height)))
}

/// The estimate-mode reconstruction of `sequence` (frames of `size`, the synthetic camera); panics when it is
/// skipped as a whole.
fn reconstruct(sequence: &Frames, size: (u32, u32)) -> Box<SfmResult> {
    let camera = *SequenceGenerator::new(&SynthConfig::default(), 0)
        .unwrap_or_else(|e| panic!("{e}"))
        .camera();
    let mut sfm = SequentialSfm::new(
        camera,
        SfmConfig {
            pose_mode: PoseMode::Estimate,
            ..SfmConfig::default()
        },
    );
    for (gray, boxes) in sequence {
        let image = GrayImage::new(size.0, size.1, gray).unwrap_or_else(|e| panic!("{e}"));
        sfm.add_frame(image, boxes, None)
            .unwrap_or_else(|e| panic!("{e}"));
    }
    let SfmOutcome::Reconstructed(result) = sfm.finish() else {
        panic!("the sequence was skipped as a whole");
    };
    result
}

/// The frames `r` registers, in order.
fn registered_frames(r: &SfmResult) -> Vec<usize> {
    r.reconstruction
        .frames
        .iter()
        .filter(|f| f.camera_from_world.is_some())
        .map(|f| f.index)
        .collect()
}

#[test]
fn blank_frames_and_a_hard_cut_split_the_sequence_with_typed_reasons() {
    let (a, size) = frames(1, 0..8).unwrap();
    let (b, _) = frames(2, 20..28).unwrap();
    let grey = vec![128u8; (size.0 * size.1) as usize];
    // Frames 0–7 street A, 8–9 grey, 10–17 street A later on, then a hard cut: 18–25 street B.
    let (a_later, _) = frames(1, 30..38).unwrap();
    let mut sequence: Frames = a;
    sequence.push((grey.clone(), Vec::new()));
    sequence.push((grey, Vec::new()));
    sequence.extend(a_later);
    sequence.extend(b);
    let result = reconstruct(&sequence, size);
    let segments = &result.stats.segments;
    println!("{segments:#?}");
    assert_eq!(segments.first().map(|s| s.first_frame), Some(0));
    assert_eq!(segments.last().map(|s| s.end_frame), Some(sequence.len()));
    for w in segments.windows(2) {
        assert_eq!(
            w[0].end_frame, w[1].first_frame,
            "segments must tile the frames: {segments:?}"
        );
    }
    // The grey frames: their own skipped segment, announced by the segment before.
    let grey_segment = segments.iter().position(|s| s.first_frame == 8).unwrap();
    assert_eq!(segments[grey_segment].end_frame, 10);
    assert!(matches!(
        segments[grey_segment].skipped,
        Some(SkipReason::TooFewFeatures { frame: 8, .. })
    ));
    assert!(matches!(
        segments[grey_segment - 1].ended_by,
        Some(SplitReason::Featureless {
            first: 8,
            last: 9,
            ..
        })
    ));
    // The hard cut at frame 18: registration is lost there and a new reconstruction starts.
    let cut = segments
        .iter()
        .find_map(|s| match s.ended_by {
            Some(SplitReason::LostTrack(l)) => Some(l.frame),
            _ => None,
        })
        .unwrap_or_else(|| panic!("no lost-track split: {segments:?}"));
    assert!(
        (18..=19).contains(&cut),
        "lost track at frame {cut}, the cut is at 18"
    );
    let reconstructed = segments.iter().filter(|s| s.registered > 0).count();
    assert_eq!(reconstructed, 1 + result.other_segments.len());
    assert!(reconstructed >= 2, "{segments:?}");
    // No frame is registered in two segments, and none across the cut.
    let all = std::iter::once(&*result).chain(&result.other_segments);
    let mut owner = vec![0usize; sequence.len()];
    for r in all {
        assert_eq!(r.reconstruction.frames.len(), sequence.len());
        let registered = registered_frames(r);
        for &f in &registered {
            owner[f] += 1;
        }
        if let (Some(lo), Some(hi)) = (registered.first(), registered.last()) {
            assert!(
                hi < &cut || lo >= &cut,
                "a reconstruction spans the cut: frames {lo}..={hi}"
            );
        }
    }
    assert!(owner.iter().all(|&o| o <= 1), "{owner:?}");
    assert!(owner[8] == 0 && owner[9] == 0, "grey frames registered");
}

#[test]
fn a_cut_before_the_initial_pair_ends_a_segment_where_registration_going_backward_is_lost() {
    // Two frames of street A, too few for an initial pair, a hard cut to street B, and another to street C: the
    // reconstruction starts on B, is lost going forward at C (which gets a segment of its own), goes back to the
    // first cut, is lost there, and the frames before it form a segment of their own.
    let (a, size) = frames(1, 0..2).unwrap();
    let (b, _) = frames(2, 20..32).unwrap();
    let (c, _) = frames(3, 10..18).unwrap();
    let mut sequence: Frames = a;
    sequence.extend(b);
    sequence.extend(c);
    let result = reconstruct(&sequence, size);
    let segments = &result.stats.segments;
    println!("{segments:#?} initial pair {:?}", result.stats.initial_pair);
    assert_eq!(segments.len(), 3, "{segments:?}");
    assert_eq!((segments[0].first_frame, segments[0].end_frame), (0, 2));
    assert!(
        matches!(segments[0].ended_by, Some(SplitReason::LostTrack(l)) if l.frame == 1),
        "{segments:?}"
    );
    assert_eq!((segments[1].first_frame, segments[1].end_frame), (2, 14));
    assert!(
        matches!(segments[1].ended_by, Some(SplitReason::LostTrack(l)) if (14..=15).contains(&l.frame)),
        "{segments:?}"
    );
    assert_eq!(segments[2].end_frame, sequence.len());
    assert!(segments[1].main);
    assert_eq!(result.stats.lost.map(|l| l.frame), Some(14));
    let registered = registered_frames(&result);
    assert_eq!(registered.first(), Some(&2), "{registered:?}");
    assert!(registered.len() >= 10, "{registered:?}");
}
