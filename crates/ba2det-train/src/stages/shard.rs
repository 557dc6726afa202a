//! `--stage gba --shard I/N`: the per-sequence part of the `gba` stage as one of `N` independent jobs.
//!
//! ```text
//! job I of N (any machine, shared RUN):   sequences at positions ≡ I (mod N) ─ SfM + global BA ─▶ RUN/reconstruction/SSSS/
//!                                         RUN/shards/gba-I-of-N.json (what the job did)
//! then one unsharded `--stage gba`:       every reconstruction cached ─ clustering, box fit, G_θ, completion ─▶ RUN/pseudo
//! ```
//! A shard computes exactly what the unsharded stage would compute for its sequences and stores it where the
//! stage caches it (`reconstruction.json`, or the report of a skipped sequence), so the unsharded call that
//! follows reads the same bytes a single run reads back after computing them: its labels are byte for byte
//! those of a single run (tested). Validation sequences and those whose 3D ground truth is used
//! (`gt_fraction`) need no reconstruction and are skipped. Clustering and box fitting take seconds per
//! sequence against minutes of SfM; they and G_θ (trained on the complete objects of every sequence) run in
//! the unsharded call.

use std::path::Path;
use std::time::Instant;

use ba2det_data::io::write_json_atomic;
use ba2det_data::kitti::TrackingDataset;
use serde::{Deserialize, Serialize};

pub use ba2det_pipeline::Shard;

use super::gba::shard_reconstruction;
use super::split::{detector_split, gt_sequences};
use super::{Ba2detConfig, RunLayout, StageOptions};
use crate::TrainError;

/// What one shard of the `gba` stage did (`RUN/shards/gba-I-of-N.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GbaShardSummary {
    /// The shard.
    pub shard: Shard,
    /// The sequences of this shard that were reconstructed now.
    pub reconstructed: Vec<String>,
    /// The sequences of this shard found already reconstructed in the run folder.
    pub cached: Vec<String>,
    /// The sequences of this shard that could not be reconstructed, with the reason (the unsharded call reuses
    /// the verdict and labels them 2D-only).
    pub failed: Vec<(String, String)>,
    /// The sequences of this shard that need no reconstruction (validation, or 3D ground truth used).
    pub not_needed: Vec<String>,
    /// Wall time, seconds.
    pub seconds: f64,
}

impl std::fmt::Display for GbaShardSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "gba shard {}: {} reconstructed, {} cached, {} failed, {} need none ({:.0} s); run the stage \
             without --shard once every shard is done",
            self.shard,
            self.reconstructed.len(),
            self.cached.len(),
            self.failed.len(),
            self.not_needed.len(),
            self.seconds
        )
    }
}

/// The file a shard's summary is written to.
pub fn shard_summary_file(layout: &RunLayout, shard: Shard) -> std::path::PathBuf {
    layout
        .root()
        .join("shards")
        .join(format!("gba-{}-of-{}.json", shard.index, shard.count))
}

/// Runs shard `shard` of the `gba` stage (see the module docs) on `data` into `run`.
///
/// # Errors
/// As [`super::run_gba`]'s reconstruction step: dataset errors naming the file (a bad sequence is recorded as
/// failed under `options.skip_bad`), [`TrainError::Selection`] for an empty training split,
/// [`TrainError::Pipeline`] when reconstruction fails outright, [`TrainError::Dataset`] when the run folder
/// cannot be written.
pub fn run_gba_shard(
    run: &Path,
    data: &Path,
    config: &Ba2detConfig,
    options: &StageOptions,
    shard: Shard,
) -> Result<GbaShardSummary, TrainError> {
    let start = Instant::now();
    let layout = RunLayout::new(run);
    // What a killed shard left half-written (a live shard's temporary files are kept).
    ba2det_data::io::remove_stale_temp_files(run)?;
    let dataset = TrackingDataset::open(data)?;
    let names = dataset.sequence_names();
    let (train, _) = detector_split(&names, &config.detector)?;
    let gt = gt_sequences(&train, config.gt_fraction);
    let mut summary = GbaShardSummary {
        shard,
        reconstructed: Vec::new(),
        cached: Vec::new(),
        failed: Vec::new(),
        not_needed: Vec::new(),
        seconds: 0.0,
    };
    for name in shard.select(&names) {
        if !train.contains(&name) || gt.contains(&name) {
            summary.not_needed.push(name);
            continue;
        }
        match shard_reconstruction(&layout, data, &name, config, options) {
            Ok((Ok(_), true)) => summary.cached.push(name),
            Ok((Ok(_), false)) => summary.reconstructed.push(name),
            Ok((Err(reason), _)) => summary.failed.push((name, reason)),
            Err(e) if options.skip_bad => {
                tracing::warn!("shard {shard}: sequence {name} not reconstructed: {e}");
                summary.failed.push((name, e.to_string()));
            }
            Err(e) => return Err(e),
        }
    }
    summary.seconds = start.elapsed().as_secs_f64();
    write_json_atomic(&shard_summary_file(&layout, shard), &summary)?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stages::{GbaConfig, run_gba};
    use burn::prelude::Device;

    /// Every file under `dir`, relative path → bytes.
    fn files(dir: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
        fn walk(root: &Path, dir: &Path, out: &mut std::collections::BTreeMap<String, Vec<u8>>) {
            for entry in std::fs::read_dir(dir).unwrap() {
                let path = entry.unwrap().path();
                if path.is_dir() {
                    walk(root, &path, out);
                } else {
                    let rel = path.strip_prefix(root).unwrap().to_string_lossy().into_owned();
                    out.insert(rel, std::fs::read(&path).unwrap());
                }
            }
        }
        let mut out = std::collections::BTreeMap::new();
        walk(dir, dir, &mut out);
        out
    }

    /// Two shards then one unsharded call write exactly the labels (and reconstructions) of a single run.
    #[test]
    fn shards_then_one_unsharded_call_give_the_bytes_of_a_single_run() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        ba2det_data::synth::render_and_open(&data, 1, 3, 8, 0.5).unwrap();
        let mut config = Ba2detConfig {
            gba: GbaConfig {
                min_complete_objects: 1,
                samples_per_object: 1,
                epochs: 1,
                max_steps: Some(2),
                ..GbaConfig::default()
            },
            ..Ba2detConfig::default()
        };
        config.pseudo.boxfit.completeness = ba2det_geom::boxfit::CompletenessConfig {
            min_view_span_deg: 0.0,
            min_points: 0,
            min_extent_fraction: 0.0,
            min_agreement: 0.0,
        };
        let (device, options) = (Device::default(), StageOptions::default());

        let single = dir.path().join("single");
        let one = run_gba(&single, &data, &config, &device, &options).unwrap();
        assert!(one.cached_reconstructions.is_empty(), "{one}");
        assert!(one.labels_3d.0 > 0, "the test needs 3D labels: {one}");

        let sharded = dir.path().join("sharded");
        let shards: Vec<GbaShardSummary> = (0..2)
            .map(|i| run_gba_shard(&sharded, &data, &config, &options, Shard::new(i, 2).unwrap()).unwrap())
            .collect();
        // Positions 0 and 2 go to shard 0 (2 is the validation sequence), 1 to shard 1.
        assert_eq!(shards[0].reconstructed.len(), 1, "{}", shards[0]);
        assert_eq!(shards[0].not_needed, vec!["0002".to_string()]);
        assert_eq!(shards[1].reconstructed.len(), 1, "{}", shards[1]);
        assert!(
            !RunLayout::new(&sharded).gba_labels().exists(),
            "a shard writes no labels"
        );
        let last = run_gba(&sharded, &data, &config, &device, &options).unwrap();
        assert_eq!(last.cached_reconstructions.len(), 2, "{last}");
        let statuses =
            |s: &super::super::GbaSummary| s.learners.iter().map(|l| l.status.clone()).collect::<Vec<_>>();
        assert_eq!(statuses(&last), statuses(&one));

        let (a, b) = (RunLayout::new(&single), RunLayout::new(&sharded));
        for (x, y) in [
            (a.gba_labels(), b.gba_labels()),
            (a.boxfit_labels(), b.boxfit_labels()),
            (a.reconstruction_root(), b.reconstruction_root()),
        ] {
            let (fx, fy) = (files(&x), files(&y));
            assert!(!fx.is_empty(), "{}", x.display());
            assert_eq!(fx.keys().collect::<Vec<_>>(), fy.keys().collect::<Vec<_>>());
            for (name, bytes) in &fx {
                // A reconstruction's report.json holds its wall times; everything else must be equal.
                if name.ends_with("report.json") {
                    continue;
                }
                assert!(
                    bytes == &fy[name],
                    "{name} differs between the single and the sharded run"
                );
            }
        }
        // Running a shard again finds its work done.
        let again = run_gba_shard(&sharded, &data, &config, &options, Shard::new(1, 2).unwrap()).unwrap();
        assert_eq!(again.cached.len(), 1, "{again}");
        assert!(shard_summary_file(&b, Shard::new(1, 2).unwrap()).is_file());
    }
}
