//! The run folder: where every artefact of a ba2det run lives. The one source of these paths, for the stages,
//! the demo and the CLI alike.

use std::path::{Path, PathBuf};

/// The folder of per-sequence reconstructions inside a run folder.
const RECONSTRUCTION_DIR: &str = "reconstruction";

/// The file name of a reconstruction (the [`ba2det_geom::Reconstruction`] as JSON) inside a sequence's or a
/// segment's output folder.
const RECONSTRUCTION_FILE: &str = "reconstruction.json";

/// Where each artefact lives inside a run folder.
///
/// ```text
/// RUN/config.toml                          the resolved Ba2detConfig
/// RUN/reconstruction/SSSS/                 per-sequence SfM outputs (reconstruction.json is the cache)
/// RUN/pseudo-boxfit/{label_02,provenance}  box-fit-only pseudo labels (the ablation baseline)
/// RUN/pseudo/{label_02,provenance,bev}     GBA-stage labels: box fit + GBA-Learner (or 3D GT, semi-supervised)
/// RUN/gba/                                 the stage's metrics; learners/CLASS/: one GBA-Learner per class
/// RUN/lba/detector/                        the detector trained on RUN/pseudo (a train_supervised run folder)
/// RUN/pseudo-lba/{label_02,provenance}     RUN/pseudo plus moving-object labels from tracking + local BA
/// RUN/round-N/{labels,detector}            self-retraining round N (1-based)
/// RUN/report.md, RUN/metrics.json          the demo's report
/// ```
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunLayout {
    root: PathBuf,
}

impl RunLayout {
    /// The layout of the run folder `root`.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// The run folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `RUN/config.toml`.
    pub fn config_file(&self) -> PathBuf {
        self.root.join("config.toml")
    }

    /// `RUN/reconstruction`: one folder per sequence below it.
    pub fn reconstruction_root(&self) -> PathBuf {
        self.root.join(RECONSTRUCTION_DIR)
    }

    /// `RUN/reconstruction/SSSS`: one sequence's SfM outputs (see [`SequenceOutputs`]).
    pub fn reconstruction_dir(&self, sequence: &str) -> PathBuf {
        self.reconstruction_root().join(sequence)
    }

    /// `RUN/reconstruction/config.toml`: the resolved SfM config of `ba2det-cli reconstruct --out RUN`.
    pub fn reconstruction_config_file(&self) -> PathBuf {
        self.reconstruction_root().join("config.toml")
    }

    /// `RUN/reconstruction/SSSS/reconstruction.json`: the cached reconstruction the label stages read.
    pub fn reconstruction_file(&self, sequence: &str) -> PathBuf {
        SequenceOutputs::new(self.reconstruction_dir(sequence)).reconstruction_file()
    }

    /// `RUN/pseudo-boxfit`: box-fit-only labels.
    pub fn boxfit_labels(&self) -> PathBuf {
        self.root.join("pseudo-boxfit")
    }

    /// `RUN/pseudo`: the GBA stage's labels.
    pub fn gba_labels(&self) -> PathBuf {
        self.root.join("pseudo")
    }

    /// `RUN/gba`: the GBA-Learner's checkpoints and the stage's metrics.
    pub fn gba_dir(&self) -> PathBuf {
        self.root.join("gba")
    }

    /// `RUN/gba/learners/CLASS`: the GBA-Learner of one class (checkpoint, training report, fingerprint).
    pub fn gba_learner_dir(&self, class: &str) -> PathBuf {
        self.gba_dir().join("learners").join(class)
    }

    /// `RUN/lba/detector`: the detector trained on the GBA labels.
    pub fn lba_detector(&self) -> PathBuf {
        self.root.join("lba").join("detector")
    }

    /// `RUN/pseudo-lba`: the GBA labels plus moving-object labels.
    pub fn lba_labels(&self) -> PathBuf {
        self.root.join("pseudo-lba")
    }

    /// `RUN/round-N` (1-based).
    pub fn round_dir(&self, round: usize) -> PathBuf {
        self.root.join(format!("round-{round}"))
    }

    /// `RUN/round-N/labels`.
    pub fn round_labels(&self, round: usize) -> PathBuf {
        self.round_dir(round).join("labels")
    }

    /// `RUN/round-N/detector`.
    pub fn round_detector(&self, round: usize) -> PathBuf {
        self.round_dir(round).join("detector")
    }

    /// A label set's per-sequence label file: `DIR/label_02/SSSS.txt`.
    pub fn label_file(labels: &Path, sequence: &str) -> PathBuf {
        crate::labels::label_file(labels, sequence)
    }

    /// A label set's per-sequence provenance file: `DIR/provenance/SSSS.json`.
    pub fn provenance_file(labels: &Path, sequence: &str) -> PathBuf {
        crate::labels::provenance_file(labels, sequence)
    }
}

/// The files the reconstruction of one sequence writes into its folder (`RUN/reconstruction/SSSS/`, or any
/// folder `ba2det-cli reconstruct` is pointed at).
///
/// ```text
/// DIR/reconstruction.json      the Reconstruction (the cache the label stages read)
/// DIR/report.json              the SequenceReport
/// DIR/cameras.txt, images.txt, points3D.txt   the COLMAP text model
/// DIR/points.ply, DIR/bev.png  the cloud and its bird's-eye picture
/// DIR/segment-FFFFFF/          the other segments of a split sequence, each with the same files
/// ```
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SequenceOutputs {
    dir: PathBuf,
}

impl SequenceOutputs {
    /// The outputs in folder `dir`.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// `DIR/reconstruction.json`.
    pub fn reconstruction_file(&self) -> PathBuf {
        self.dir.join(RECONSTRUCTION_FILE)
    }

    /// `DIR/segment-FFFFFF`: the segment of a split sequence whose first registered frame is `first_frame`.
    pub fn segment(&self, first_frame: usize) -> Self {
        Self::new(self.dir.join(format!("segment-{first_frame:06}")))
    }
}
