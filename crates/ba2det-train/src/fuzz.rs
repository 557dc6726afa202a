//! Byte-wise fuzzing of every parser a user's files reach: KITTI tracking and object labels, calibration,
//! poses, OXTS, a whole sequence folder, the JSON manifest, the TOML configs, and checkpoint loading.
//!
//! Nightly Rust (cargo-fuzz) is not available here, so this is a plain mutation fuzzer: each case takes a valid
//! file of one [`Target`], applies 1–8 random byte-wise mutations (bit flips, replaced, inserted and deleted
//! bytes, "interesting" tokens such as `nan`, `-1e309`, `99999999999999999999`, cut-offs, duplicated chunks)
//! and feeds it to the parser. An `Err` is the expected answer to most mutations; a panic, or a case slower than
//! [`SLOW_CASE`], is a finding. Mutations are drawn from a seeded ChaCha RNG, so a run is reproducible from its
//! seed.
//!
//! The harness lives in this crate because it is the one that depends on every parser's owner: `ba2det-data`
//! (labels, calibration, poses, OXTS, manifest, sequence folders), `ba2det-model` (checkpoints) and this crate
//! (configs). `examples/fuzz.rs` runs it for minutes; a test runs it for a few seconds.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ba2det_data::kitti::{self, OxtsPacket, TrackingCalib, TrackingDataset};
use ba2det_data::manifest::Manifest;
use ba2det_model::DetectorConfig;
use burn::prelude::Device;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::TrainingConfig;
use crate::demo::DemoRunConfig;

/// A case that takes longer than this is a finding (a parser that loops or allocates without bound).
pub const SLOW_CASE: Duration = Duration::from_secs(2);

/// What is fuzzed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Target {
    /// `label_02/SSSS.txt` ([`kitti::tracking::parse_tracking_labels`]).
    TrackingLabels,
    /// An object-benchmark label file ([`kitti::object::parse_object_labels`]).
    ObjectLabels,
    /// `calib/SSSS.txt` ([`kitti::calib::parse_calib`], then the camera from P2).
    Calib,
    /// `poses/SSSS.txt` ([`kitti::poses::parse_poses`]).
    Poses,
    /// `oxts/SSSS.txt` ([`kitti::read_oxts`], then [`kitti::poses_from_oxts`]).
    Oxts,
    /// A whole sequence folder ([`TrackingDataset::load_sequence`]) with one of its label, calibration, pose or
    /// image files mutated: the checks across files (sizes, frames, rows).
    Sequence,
    /// A JSON manifest (`serde_json` + [`Manifest::validate`]).
    Manifest,
    /// A whole-run config, `configs/ba2det_*.toml` ([`DemoRunConfig::from_toml_str`] + validate).
    RunConfig,
    /// A detector training config, `configs/detector_*.toml` (TOML + [`TrainingConfig::validate`]).
    TrainingConfig,
    /// A checkpoint's `model.json` ([`ba2det_model::checkpoint::load_checkpoint_config`]).
    CheckpointConfig,
    /// A checkpoint's `model.safetensors` ([`ba2det_model::load_checkpoint`] of a small network).
    CheckpointWeights,
}

impl Target {
    /// Every target, in report order.
    pub const ALL: [Target; 11] = [
        Self::TrackingLabels,
        Self::ObjectLabels,
        Self::Calib,
        Self::Poses,
        Self::Oxts,
        Self::Sequence,
        Self::Manifest,
        Self::RunConfig,
        Self::TrainingConfig,
        Self::CheckpointConfig,
        Self::CheckpointWeights,
    ];

    /// The target's name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::TrackingLabels => "tracking labels",
            Self::ObjectLabels => "object labels",
            Self::Calib => "calibration",
            Self::Poses => "poses",
            Self::Oxts => "oxts",
            Self::Sequence => "sequence folder",
            Self::Manifest => "manifest",
            Self::RunConfig => "run config",
            Self::TrainingConfig => "training config",
            Self::CheckpointConfig => "checkpoint model.json",
            Self::CheckpointWeights => "checkpoint weights",
        }
    }
}

/// One input that made a parser panic or run too long.
#[derive(Debug, Clone)]
pub struct Finding {
    /// The target.
    pub target: Target,
    /// The case number within the run.
    pub case: u64,
    /// The panic message, or how long the case took.
    pub what: String,
    /// The mutated input.
    pub input: Vec<u8>,
}

/// Counts for one target.
#[derive(Debug, Clone, Default)]
pub struct TargetCounts {
    /// Cases run.
    pub cases: u64,
    /// Cases the parser accepted.
    pub accepted: u64,
    /// Cases the parser refused with an error.
    pub refused: u64,
    /// Seconds spent in this target's cases.
    pub seconds: f64,
}

/// What a run found.
#[derive(Debug, Clone, Default)]
pub struct FuzzReport {
    /// Per target, in [`Target::ALL`] order.
    pub targets: Vec<(Target, TargetCounts)>,
    /// Panics and slow cases, in the order found.
    pub findings: Vec<Finding>,
    /// Wall time of the run, seconds.
    pub seconds: f64,
}

impl FuzzReport {
    /// Cases run over all targets.
    pub fn cases(&self) -> u64 {
        self.targets.iter().map(|(_, c)| c.cases).sum()
    }

    /// Cases per minute over the whole run.
    pub fn cases_per_minute(&self) -> f64 {
        self.cases() as f64 * 60.0 / self.seconds.max(1e-9)
    }
}

impl std::fmt::Display for FuzzReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{} cases in {:.1} s ({:.0} cases/min), {} findings",
            self.cases(),
            self.seconds,
            self.cases_per_minute(),
            self.findings.len()
        )?;
        writeln!(
            f,
            "{:<24} {:>9} {:>9} {:>9} {:>11}",
            "target", "cases", "accepted", "refused", "cases/min"
        )?;
        for (target, c) in &self.targets {
            writeln!(
                f,
                "{:<24} {:>9} {:>9} {:>9} {:>11.0}",
                target.name(),
                c.cases,
                c.accepted,
                c.refused,
                c.cases as f64 * 60.0 / c.seconds.max(1e-9)
            )?;
        }
        for finding in &self.findings {
            writeln!(
                f,
                "FINDING {} case {}: {}",
                finding.target.name(),
                finding.case,
                finding.what
            )?;
        }
        Ok(())
    }
}

/// The valid files the cases start from, and the folders the file-based parsers read.
struct Corpus {
    work: PathBuf,
    dataset: PathBuf,
    sequence: String,
    labels: Vec<u8>,
    object_labels: Vec<u8>,
    calib: Vec<u8>,
    poses: Vec<u8>,
    oxts: Vec<u8>,
    image: Vec<u8>,
    manifest: Vec<u8>,
    run_configs: Vec<Vec<u8>>,
    training_configs: Vec<Vec<u8>>,
    model_json: Vec<u8>,
    weights: Vec<u8>,
}

/// The config files in `configs/` the cases start from.
const RUN_CONFIGS: [&str; 4] = [
    include_str!("../../../configs/ba2det_cpu_synth.toml"),
    include_str!("../../../configs/ba2det_demo.toml"),
    include_str!("../../../configs/ba2det_kitti.toml"),
    include_str!("../../../configs/ba2det_quick.toml"),
];
const TRAINING_CONFIGS: [&str; 2] = [
    include_str!("../../../configs/detector_cpu_synth.toml"),
    include_str!("../../../configs/detector_gpu_kitti.toml"),
];

/// A small detector, so that a weights case costs milliseconds.
fn small_detector() -> DetectorConfig {
    DetectorConfig {
        input_width: 64,
        input_height: 32,
        neck_channels: 8,
        head_channels: 8,
        ..DetectorConfig::default()
    }
}

fn read(path: &Path) -> Result<Vec<u8>, String> {
    std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))
}

impl Corpus {
    /// Writes a tiny synthetic sequence (3 frames) with OXTS packets, and a small checkpoint, under `work`.
    fn new(work: &Path, device: &Device) -> Result<Self, String> {
        let dataset = work.join("data");
        let opened =
            ba2det_data::synth::render_and_open(&dataset, 7, 1, 3, 0.25).map_err(|e| e.to_string())?;
        let sequence = opened.sequence_names()[0].clone();
        let seq = opened.load_sequence(&sequence).map_err(|e| e.to_string())?;
        let packets: Vec<OxtsPacket> = (0..3)
            .map(|i| OxtsPacket::at(49.0 + f64::from(i) * 1e-5, 8.4, 110.0, 0.01, 0.0, 1.2))
            .collect();
        let oxts_path = work.join("oxts.txt");
        kitti::oxts::write_oxts(&oxts_path, &packets).map_err(|e| e.to_string())?;
        let objects: Vec<kitti::KittiObject> = seq.labels.iter().map(|l| l.object.clone()).collect();
        let manifest =
            serde_json::to_vec_pretty(&Manifest::from_sequence(&seq)).map_err(|e| e.to_string())?;
        let checkpoint = work.join("checkpoint");
        let config = small_detector();
        ba2det_model::save_checkpoint(&checkpoint, &config.init(device), &config)
            .map_err(|e| e.to_string())?;
        let file = |folder: &str, ext: &str| opened.file(folder, &sequence, ext);
        Ok(Self {
            work: work.to_path_buf(),
            labels: read(&file("label_02", "txt"))?,
            object_labels: kitti::object::format_object_labels(&objects).into_bytes(),
            calib: read(&file("calib", "txt"))?,
            poses: read(&file("poses", "txt"))?,
            oxts: read(&oxts_path)?,
            image: read(&seq.frames[1].image_path)?,
            manifest,
            run_configs: RUN_CONFIGS.iter().map(|s| s.as_bytes().to_vec()).collect(),
            training_configs: TRAINING_CONFIGS.iter().map(|s| s.as_bytes().to_vec()).collect(),
            model_json: read(&checkpoint.join(ba2det_model::checkpoint::CONFIG_FILE))?,
            weights: read(&checkpoint.join(ba2det_model::checkpoint::WEIGHTS_FILE))?,
            dataset,
            sequence,
        })
    }
}

/// Tokens that parsers of numbers and structure tend to mishandle.
const TOKENS: [&[u8]; 22] = [
    b"nan",
    b"NaN",
    b"inf",
    b"-inf",
    b"1e309",
    b"-1e309",
    b"1e-320",
    b"-0",
    b"0",
    b"-1",
    b"99999999999999999999",
    b"4294967296",
    b"-9223372036854775809",
    b"18446744073709551616",
    b"\n",
    b" ",
    b"\t",
    b"\r\n",
    b"\"",
    b"[",
    b"}",
    b"\xff\xfe",
];

/// Applies 1–8 byte-wise mutations to `input`. For binary files with a header (`header` > 0 bytes: PNG,
/// SafeTensors), half of the mutations fall inside the header, where the structure is.
fn mutate(input: &[u8], rng: &mut ChaCha8Rng, header: usize) -> Vec<u8> {
    let mut out = input.to_vec();
    let count = rng.random_range(1..=8);
    for _ in 0..count {
        let len = out.len();
        let at = |rng: &mut ChaCha8Rng, len: usize| -> usize {
            if len == 0 {
                0
            } else if header > 0 && rng.random_bool(0.5) {
                rng.random_range(0..header.min(len))
            } else {
                rng.random_range(0..len)
            }
        };
        match rng.random_range(0..9) {
            0 if len > 0 => {
                let i = at(rng, len);
                out[i] ^= 1 << rng.random_range(0..8);
            }
            1 if len > 0 => {
                let i = at(rng, len);
                out[i] = rng.random();
            }
            2 => {
                let i = at(rng, len + 1).min(len);
                out.insert(i, rng.random());
            }
            3 if len > 0 => {
                let i = at(rng, len);
                let n = rng.random_range(1..=16).min(len - i);
                out.drain(i..i + n);
            }
            4 => {
                let i = at(rng, len + 1).min(len);
                let token = TOKENS[rng.random_range(0..TOKENS.len())];
                out.splice(i..i, token.iter().copied());
            }
            5 if len > 0 => {
                // Replace a whitespace-delimited token (a number, a key) with an interesting one.
                let i = at(rng, len);
                let start = out[..i]
                    .iter()
                    .rposition(u8::is_ascii_whitespace)
                    .map_or(0, |p| p + 1);
                let end = out[i..]
                    .iter()
                    .position(u8::is_ascii_whitespace)
                    .map_or(len, |p| i + p);
                let token = TOKENS[rng.random_range(0..TOKENS.len())];
                out.splice(start..end, token.iter().copied());
            }
            6 if len > 0 => {
                let i = at(rng, len);
                out.truncate(i);
            }
            7 if len > 0 => {
                let i = at(rng, len);
                let n = rng.random_range(1..=64).min(len - i);
                let chunk: Vec<u8> = out[i..i + n].to_vec();
                let j = at(rng, out.len() + 1).min(out.len());
                out.splice(j..j, chunk);
            }
            _ if len > 0 => {
                // Swap two lines (or any two positions).
                let (i, j) = (at(rng, len), at(rng, len));
                out.swap(i, j);
            }
            _ => out.push(rng.random()),
        }
    }
    out
}

/// The length of a SafeTensors header (8-byte length + JSON), for [`mutate`].
fn safetensors_header(bytes: &[u8]) -> usize {
    bytes
        .get(..8)
        .and_then(|b| <[u8; 8]>::try_from(b).ok())
        .map_or(0, |b| 8 + u64::from_le_bytes(b) as usize)
        .min(bytes.len())
}

/// Runs one case of `target` on `input`: `Ok(true)` accepted, `Ok(false)` refused with an error.
fn run_case(target: Target, input: &[u8], corpus: &Corpus, device: &Device) -> Result<bool, String> {
    let text = || String::from_utf8_lossy(input).into_owned();
    let path = Path::new("fuzz-input");
    let accepted = match target {
        Target::TrackingLabels => kitti::tracking::parse_tracking_labels(&text(), path).is_ok(),
        Target::ObjectLabels => kitti::object::parse_object_labels(&text(), path).is_ok(),
        Target::Calib => kitti::calib::parse_calib(&text(), path)
            .and_then(|c: TrackingCalib| c.camera(1242, 375))
            .is_ok(),
        Target::Poses => kitti::poses::parse_poses(&text(), path).is_ok(),
        Target::Oxts => {
            let file = corpus.work.join("case-oxts.txt");
            std::fs::write(&file, input).map_err(|e| e.to_string())?;
            match kitti::read_oxts(&file) {
                Ok(packets) => {
                    let calib = kitti::calib::parse_calib(&String::from_utf8_lossy(&corpus.calib), path)
                        .map_err(|e| e.to_string())?;
                    let _ = kitti::poses_from_oxts(&packets, &calib);
                    true
                }
                Err(_) => false,
            }
        }
        Target::Sequence => return Err("run_sequence_case".into()),
        Target::Manifest => match serde_json::from_slice::<Manifest>(input) {
            Ok(manifest) => manifest.validate(path).is_ok(),
            Err(_) => false,
        },
        Target::RunConfig => match DemoRunConfig::from_toml_str(&text()) {
            Ok(config) => config.validate().is_ok(),
            Err(_) => false,
        },
        Target::TrainingConfig => match toml::from_str::<TrainingConfig>(&text()) {
            Ok(config) => config.validate().is_ok(),
            Err(_) => false,
        },
        Target::CheckpointConfig => {
            let dir = corpus.work.join("case-config");
            ba2det_data::io::write_atomic(&dir.join(ba2det_model::checkpoint::CONFIG_FILE), input)
                .map_err(|e| e.to_string())?;
            ba2det_model::checkpoint::load_checkpoint_config(&dir).is_ok()
        }
        Target::CheckpointWeights => {
            let dir = corpus.work.join("case-weights");
            ba2det_data::io::write_atomic(
                &dir.join(ba2det_model::checkpoint::CONFIG_FILE),
                &corpus.model_json,
            )
            .map_err(|e| e.to_string())?;
            ba2det_data::io::write_atomic(&dir.join(ba2det_model::checkpoint::WEIGHTS_FILE), input)
                .map_err(|e| e.to_string())?;
            ba2det_model::load_checkpoint(&dir, device).is_ok()
        }
    };
    Ok(accepted)
}

/// The files of the corpus sequence a [`Target::Sequence`] case may mutate: (path, valid bytes, header length).
fn sequence_files(corpus: &Corpus) -> Vec<(PathBuf, &[u8], usize)> {
    let root = &corpus.dataset;
    let s = &corpus.sequence;
    vec![
        (
            root.join("label_02").join(format!("{s}.txt")),
            &corpus.labels[..],
            0,
        ),
        (root.join("calib").join(format!("{s}.txt")), &corpus.calib[..], 0),
        (root.join("poses").join(format!("{s}.txt")), &corpus.poses[..], 0),
        (
            root.join("image_02").join(s).join("000001.png"),
            &corpus.image[..],
            64.min(corpus.image.len()),
        ),
    ]
}

/// Fuzzes every target in turn (round robin) for `duration`, from `seed`, with scratch files under `work`.
///
/// # Errors
/// A message when the corpus cannot be written (a scratch-folder problem, not a finding).
pub fn fuzz(duration: Duration, seed: u64, work: &Path, device: &Device) -> Result<FuzzReport, String> {
    let corpus = Corpus::new(work, device)?;
    let dataset = TrackingDataset::open(&corpus.dataset).map_err(|e| e.to_string())?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut report = FuzzReport {
        targets: Target::ALL
            .iter()
            .map(|&t| (t, TargetCounts::default()))
            .collect(),
        ..FuzzReport::default()
    };
    // Panics are findings: catch them quietly and keep the message.
    let message: Arc<Mutex<Option<String>>> = Arc::new(Mutex::new(None));
    let previous_hook = std::panic::take_hook();
    {
        let message = Arc::clone(&message);
        std::panic::set_hook(Box::new(move |info| {
            if let Ok(mut m) = message.lock() {
                *m = Some(info.to_string());
            }
        }));
    }
    let start = Instant::now();
    let mut case = 0u64;
    let weights_header = safetensors_header(&corpus.weights);
    'run: while start.elapsed() < duration {
        for (index, &target) in Target::ALL.iter().enumerate() {
            if start.elapsed() >= duration {
                break 'run;
            }
            let (input, restore) = match target {
                Target::TrackingLabels => (mutate(&corpus.labels, &mut rng, 0), None),
                Target::ObjectLabels => (mutate(&corpus.object_labels, &mut rng, 0), None),
                Target::Calib => (mutate(&corpus.calib, &mut rng, 0), None),
                Target::Poses => (mutate(&corpus.poses, &mut rng, 0), None),
                Target::Oxts => (mutate(&corpus.oxts, &mut rng, 0), None),
                Target::Sequence => {
                    let files = sequence_files(&corpus);
                    let (path, valid, header) = &files[rng.random_range(0..files.len())];
                    let input = mutate(valid, &mut rng, *header);
                    (input, Some((path.clone(), valid.to_vec())))
                }
                Target::Manifest => (mutate(&corpus.manifest, &mut rng, 0), None),
                Target::RunConfig => {
                    let valid = &corpus.run_configs[rng.random_range(0..corpus.run_configs.len())];
                    (mutate(valid, &mut rng, 0), None)
                }
                Target::TrainingConfig => {
                    let valid = &corpus.training_configs[rng.random_range(0..corpus.training_configs.len())];
                    (mutate(valid, &mut rng, 0), None)
                }
                Target::CheckpointConfig => (mutate(&corpus.model_json, &mut rng, 0), None),
                Target::CheckpointWeights => (mutate(&corpus.weights, &mut rng, weights_header), None),
            };
            case += 1;
            let t = Instant::now();
            let outcome = catch_unwind(AssertUnwindSafe(|| match &restore {
                Some((path, _)) => {
                    std::fs::write(path, &input).map_err(|e| e.to_string())?;
                    Ok(dataset.load_sequence(&corpus.sequence).is_ok())
                }
                None => run_case(target, &input, &corpus, device),
            }));
            let elapsed = t.elapsed();
            if let Some((path, valid)) = &restore {
                std::fs::write(path, valid).map_err(|e| format!("{}: {e}", path.display()))?;
            }
            let counts = &mut report.targets[index].1;
            counts.cases += 1;
            counts.seconds += elapsed.as_secs_f64();
            match outcome {
                Ok(Ok(true)) => counts.accepted += 1,
                Ok(Ok(false)) => counts.refused += 1,
                Ok(Err(scratch)) => return Err(scratch),
                Err(_) => {
                    let what = message
                        .lock()
                        .ok()
                        .and_then(|mut m| m.take())
                        .unwrap_or_else(|| "panic".into());
                    report.findings.push(Finding {
                        target,
                        case,
                        what: format!("panic: {what}"),
                        input: input.clone(),
                    });
                }
            }
            if elapsed > SLOW_CASE {
                report.findings.push(Finding {
                    target,
                    case,
                    what: format!("slow: {:.1} s", elapsed.as_secs_f64()),
                    input,
                });
            }
        }
    }
    std::panic::set_hook(previous_hook);
    report.seconds = start.elapsed().as_secs_f64();
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutations_are_reproducible_from_the_seed_and_change_the_input() {
        let input = b"0 0 Car 0 0 -1.5 10.0 20.0 30.0 40.0 1.5 1.6 3.9 1.0 1.6 20.0 0.1\n".to_vec();
        let a: Vec<Vec<u8>> = {
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            (0..50).map(|_| mutate(&input, &mut rng, 0)).collect()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let b: Vec<Vec<u8>> = (0..50).map(|_| mutate(&input, &mut rng, 0)).collect();
        assert_eq!(a, b);
        let changed = a.iter().filter(|m| **m != input).count();
        assert!(changed >= 45, "only {changed} of 50 mutations changed the input");
    }

    #[test]
    fn a_few_seconds_of_fuzzing_find_no_panic_in_any_parser() {
        let dir = tempfile::tempdir().unwrap();
        let report = fuzz(Duration::from_secs(4), 1, dir.path(), &Device::default()).unwrap();
        eprintln!("{report}");
        for (target, counts) in &report.targets {
            assert!(counts.cases >= 1, "{} never ran", target.name());
        }
        let refused: u64 = report.targets.iter().map(|(_, c)| c.refused).sum();
        assert!(
            refused > 0,
            "no mutation was refused: the harness does not reach the parsers"
        );
        assert!(report.findings.is_empty(), "{report}");
    }
}
