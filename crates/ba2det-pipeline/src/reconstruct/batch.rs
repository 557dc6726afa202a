//! Many sequences at once: [`reconstruct_sequence`] for each, on a pool of threads, each into its folder of a
//! run folder.

use ba2det_data::DatasetError;
use ba2det_geom::sfm::SfmConfig;
use indicatif::{MultiProgress, ProgressDrawTarget};
use rayon::prelude::*;

use super::input::SequenceInput;
use super::run::{SequenceReport, reconstruct_sequence};
use crate::{PipelineError, RunLayout, progress};

/// Reconstructs every sequence of `inputs` with `config` into `layout.reconstruction_dir(name)`, `jobs`
/// sequences at the same time (at least 1, at most one per sequence) on a pool of threads of its own. With
/// `progress`, each sequence shows a bar of its frames.
///
/// Returns one result per entry of `inputs`, in its order: a sequence that fails does not stop the others.
///
/// # Errors
/// The outer [`PipelineError::Invalid`] when the pool of threads cannot be started; per sequence,
/// [`PipelineError::Dataset`] when its folder cannot be created, or what [`reconstruct_sequence`] returns.
pub fn reconstruct_sequences(
    inputs: &[SequenceInput],
    config: &SfmConfig,
    layout: &RunLayout,
    jobs: usize,
    progress: bool,
) -> Result<Vec<Result<SequenceReport, PipelineError>>, PipelineError> {
    let threads = jobs.clamp(1, inputs.len().max(1));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| PipelineError::Invalid {
            path: layout.reconstruction_root(),
            reason: format!("starting {threads} reconstruction threads: {e}"),
        })?;
    let bars = if progress {
        MultiProgress::new()
    } else {
        MultiProgress::with_draw_target(ProgressDrawTarget::hidden())
    };
    Ok(pool.install(|| {
        inputs
            .par_iter()
            .with_max_len(1)
            .map(|input| {
                let frames = input.image_paths.len() as u64;
                let bar = bars.add(progress::bar(progress, frames, &input.name, "frames", true));
                let dir = layout.reconstruction_dir(&input.name);
                let result = std::fs::create_dir_all(&dir)
                    .map_err(|e| PipelineError::from(DatasetError::io(&dir, e)))
                    .and_then(|()| {
                        reconstruct_sequence(input, config, &dir, &|done, _| bar.set_position(done as u64))
                    });
                if result.is_err() {
                    // No partial output: the folder goes again when the failure left it empty.
                    let _ = std::fs::remove_dir(&dir);
                }
                bar.finish_with_message(match &result {
                    Ok(r) if r.skipped.is_some() => "skipped".to_string(),
                    Ok(r) => format!("done, {:.1} frames/s", r.frames_per_second),
                    Err(_) => "failed".to_string(),
                });
                result
            })
            .collect()
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SequenceOutputs;
    use crate::reconstruct::open_sequences;

    #[test]
    fn every_sequence_gets_its_result_in_input_order_and_a_failure_stops_no_other() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        ba2det_data::synth::render_and_open(&data, 3, 1, 8, 0.25).unwrap();
        let mut inputs = open_sequences(&data, None).unwrap();
        let mut broken = inputs[0].clone();
        broken.name = "broken".into();
        broken.image_paths = vec![dir.path().join("missing.png"); broken.image_paths.len()];
        inputs.insert(0, broken);
        let layout = RunLayout::new(dir.path().join("run"));
        let results = reconstruct_sequences(&inputs, &SfmConfig::default(), &layout, 2, false).unwrap();
        assert_eq!(results.len(), 2);
        assert!(results[0].is_err(), "{:?}", results[0]);
        let report = results[1].as_ref().unwrap();
        assert_eq!(report.sequence, inputs[1].name);
        let outputs = SequenceOutputs::new(layout.reconstruction_dir(&inputs[1].name));
        assert!(outputs.dir().join("report.json").is_file());
    }

    /// What `ba2det-cli reconstruct --shard I/N` does: the shards together write the bytes of one call.
    #[test]
    fn two_shards_write_the_reconstructions_of_one_call() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        ba2det_data::synth::render_and_open(&data, 1, 3, 8, 0.5).unwrap();
        let inputs = open_sequences(&data, None).unwrap();
        // The rendered poses, as `--poses given` (8 frames are too few to start a monocular reconstruction).
        let config = SfmConfig {
            pose_mode: ba2det_geom::sfm::PoseMode::Given,
            ..SfmConfig::default()
        };
        let one = RunLayout::new(dir.path().join("one"));
        reconstruct_sequences(&inputs, &config, &one, 1, false).unwrap();
        let sharded = RunLayout::new(dir.path().join("sharded"));
        for index in 0..2 {
            let shard = crate::Shard::new(index, 2).unwrap();
            reconstruct_sequences(&shard.select(&inputs), &config, &sharded, 1, false).unwrap();
        }
        for input in &inputs {
            let (a, b) = (
                one.reconstruction_file(&input.name),
                sharded.reconstruction_file(&input.name),
            );
            assert!(a.is_file(), "{}", a.display());
            assert!(
                std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(),
                "{} differs",
                input.name
            );
        }
    }

    #[test]
    fn no_sequences_give_no_results_and_write_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let layout = RunLayout::new(dir.path().join("run"));
        let results = reconstruct_sequences(&[], &SfmConfig::default(), &layout, 4, false).unwrap();
        assert!(results.is_empty());
        assert!(!layout.root().exists());
    }
}
