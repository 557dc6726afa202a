//! The segments of a sequence: runs of featureless frames split it, each segment is reconstructed with its own
//! frames and tracks numbered from 0 ([`clip_tracks`]), and its results are moved back to the sequence's frame
//! numbers ([`rebase`], [`shift_skip`]).

use crate::reconstruction::ReconstructedFrame;
use crate::sfm::report::{SegmentReport, SfmResult, SkipReason, SplitReason};
use crate::sfm::tracker::Track;

use super::FrameInput;

/// Segments between runs of frames with fewer than `min_tracks` live tracks; the runs are skipped segments.
pub(super) fn featureless_split(frames: &[FrameInput], min_tracks: usize) -> Vec<SegmentReport> {
    let segment = |first_frame, end_frame, skipped| SegmentReport {
        first_frame,
        end_frame,
        registered: 0,
        skipped,
        ended_by: None,
        main: false,
    };
    let mut out: Vec<SegmentReport> = Vec::new();
    let mut f = 0;
    while f < frames.len() {
        let featureless = frames[f].live_tracks < min_tracks;
        let first = f;
        while f < frames.len() && (frames[f].live_tracks < min_tracks) == featureless {
            f += 1;
        }
        if featureless {
            let tracks = frames[first..f].iter().map(|x| x.live_tracks).min().unwrap_or(0);
            let reason = SplitReason::Featureless {
                first,
                last: f - 1,
                tracks,
                need: min_tracks,
            };
            if let Some(previous) = out.last_mut() {
                previous.ended_by = Some(reason);
            }
            out.push(segment(
                first,
                f,
                Some(SkipReason::TooFewFeatures {
                    frame: first,
                    tracks: frames[first].live_tracks,
                    need: min_tracks,
                }),
            ));
        } else {
            out.push(segment(first, f, None));
        }
    }
    out
}

/// The parts of `tracks` inside frames `s..e`, renumbered from `s`, with at least two pixels.
pub(super) fn clip_tracks(tracks: &[Track], s: usize, e: usize) -> Vec<Track> {
    tracks
        .iter()
        .filter_map(|t| {
            let first = t.first_frame.max(s);
            let end = (t.last_frame() + 1).min(e);
            (end >= first + 2).then(|| Track {
                first_frame: first - s,
                pixels: t.pixels[first - t.first_frame..end - t.first_frame].to_vec(),
                intensity: t.intensity,
            })
        })
        .collect()
}

/// Moves a segment's skip reason to the frame numbers of the sequence (the segment starts at frame `s`).
pub(super) fn shift_skip(reason: SkipReason, s: usize) -> SkipReason {
    match reason {
        SkipReason::TooFewFeatures { frame, tracks, need } => SkipReason::TooFewFeatures {
            frame: frame + s,
            tracks,
            need,
        },
        SkipReason::MissingPoses { frame } => SkipReason::MissingPoses { frame: frame + s },
        other => other,
    }
}

/// Moves a segment's result (frames numbered from 0) to the frame numbers of the sequence of `n` frames.
pub(super) fn rebase(result: &mut SfmResult, s: usize, n: usize) {
    let recon = &mut result.reconstruction;
    let mut frames: Vec<ReconstructedFrame> = (0..n)
        .map(|index| ReconstructedFrame {
            index,
            camera_from_world: None,
        })
        .collect();
    for f in &recon.frames {
        frames[f.index + s].camera_from_world = f.camera_from_world;
    }
    recon.frames = frames;
    for p in &mut recon.points {
        for o in &mut p.observations {
            o.frame += s;
        }
    }
    let stats = &mut result.stats;
    stats.initial_pair = stats.initial_pair.map(|(a, b)| (a + s, b + s));
    if let Some(l) = &mut stats.lost {
        l.frame += s;
    }
}
