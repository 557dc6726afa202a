//! Bad input, class by class, through the real `ba2det-cli` binary: each case must end with exit code 1 (neither
//! success nor a panic's 101), one line on stderr that starts with `error:` and names the file (and line) and
//! what is wrong, and no output folder.
//!
//! Each case starts from a tiny synthetic dataset (one sequence of 3 frames at a quarter of KITTI's size), breaks
//! one thing and runs `ba2det-cli reconstruct` (or `eval`, `detect`) on it.

// Helpers outside `#[test]` functions are test code too: a failed set-up should fail the test loudly.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};

const BIN: &str = env!("CARGO_BIN_EXE_ba2det-cli");

/// A scratch folder of its own for each case, removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn new() -> Self {
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        let dir = std::env::temp_dir().join(format!(
            "ba2det-bad-input-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    /// A fresh dataset in `data/`: sequence 0000, frames 0–2, with labels, calibration and poses.
    fn dataset(&self) -> PathBuf {
        let data = self.0.join("data");
        ba2det_data::synth::render_and_open(&data, 3, 1, 3, 0.25).unwrap();
        data
    }

    fn out(&self) -> PathBuf {
        self.0.join("out")
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs the binary and returns its one error line, after checking the exit code and that stderr is that line.
fn fails(args: &[&str]) -> String {
    let output = Command::new(BIN)
        .args(args)
        .env("RUST_LOG", "off")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert_eq!(
        output.status.code(),
        Some(1),
        "ba2det-cli {args:?}: exit {:?}, stderr:\n{stderr}",
        output.status
    );
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "ba2det-cli {args:?}: not one line:\n{stderr}");
    assert!(lines[0].starts_with("error: "), "{}", lines[0]);
    lines[0].to_string()
}

/// Reconstructs `data` into `out` and expects a failure whose line holds every one of `needles`.
fn reconstruct_fails(data: &Path, out: &Path, extra: &[&str], needles: &[&str]) -> String {
    let mut args = vec![
        "reconstruct",
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let line = fails(&args);
    for needle in needles {
        assert!(line.contains(needle), "{needle:?} not in: {line}");
    }
    assert!(!out.exists(), "partial output in {}: {line}", out.display());
    line
}

/// `line` with its whitespace-separated token `i` replaced by `value`.
fn replace_token(line: &str, i: usize, value: &str) -> String {
    let mut tokens: Vec<&str> = line.split_whitespace().collect();
    tokens[i] = value;
    tokens.join(" ")
}

/// Replaces line `n` (1-based) of the text file `path` by `to`.
fn set_line(path: &Path, n: usize, to: &str) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    lines[n - 1] = to.to_owned();
    std::fs::write(path, lines.join("\n") + "\n").unwrap();
}

fn first_line(path: &Path) -> String {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .next()
        .unwrap()
        .to_owned()
}

#[test]
fn bad_images_are_named() {
    let s = Scratch::new();
    let data = s.dataset();
    let frame = data.join("image_02/0000/000001.png");
    let good = std::fs::read(&frame).unwrap();

    // A frame of another size: one of a dataset rendered at another scale.
    let smaller = s.0.join("smaller");
    ba2det_data::synth::render_and_open(&smaller, 3, 1, 2, 0.2).unwrap();
    std::fs::copy(smaller.join("image_02/0000/000001.png"), &frame).unwrap();
    let line = reconstruct_fails(
        &data,
        &s.out(),
        &[],
        &[
            "image_02/0000/000001.png",
            "frame 1 is",
            "first image",
            "one size",
        ],
    );
    eprintln!("another size: {line}");

    std::fs::write(&frame, b"").unwrap();
    let line = reconstruct_fails(&data, &s.out(), &[], &["image_02/0000/000001.png"]);
    eprintln!("empty: {line}");

    std::fs::write(&frame, b"Car 0 0 -10 1 2 3 4\n").unwrap();
    let line = reconstruct_fails(&data, &s.out(), &[], &["image_02/0000/000001.png"]);
    eprintln!("not an image: {line}");

    // Cut inside the pixel data: the header (and so the size) still reads, the decoding fails.
    std::fs::write(&frame, &good[..good.len() / 2]).unwrap();
    let line = fails(&[
        "reconstruct",
        "--data",
        data.to_str().unwrap(),
        "--out",
        s.out().to_str().unwrap(),
    ]);
    assert!(line.contains("image_02/0000/000001.png"), "{line}");
    assert!(
        !s.out().join("reconstruction/0000").exists(),
        "a sequence folder is left behind: {line}"
    );
    eprintln!("truncated: {line}");
    std::fs::write(&frame, &good).unwrap();
    // What the truncated case wrote before it failed: the resolved config.
    std::fs::remove_dir_all(s.out()).unwrap();

    for i in [1, 2] {
        std::fs::remove_file(data.join(format!("image_02/0000/{i:06}.png"))).unwrap();
    }
    let labels = data.join("label_02/0000.txt");
    let frame0: String = std::fs::read_to_string(&labels)
        .unwrap()
        .lines()
        .filter(|l| l.starts_with("0 "))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&labels, frame0).unwrap();
    let line = reconstruct_fails(
        &data,
        &s.out(),
        &[],
        &["image_02/0000", "1 frame(s)", "at least 2"],
    );
    eprintln!("one frame: {line}");

    std::fs::remove_file(data.join("image_02/0000/000000.png")).unwrap();
    let line = reconstruct_fails(&data, &s.out(), &[], &["image_02/0000", "holds no PNG"]);
    eprintln!("no frame: {line}");
}

#[test]
fn bad_calibration_is_named() {
    let s = Scratch::new();
    let data = s.dataset();
    let calib = data.join("calib/0000.txt");
    let good = std::fs::read_to_string(&calib).unwrap();
    let p2 = good.lines().find(|l| l.starts_with("P2:")).unwrap().to_owned();

    std::fs::remove_file(&calib).unwrap();
    let line = reconstruct_fails(&data, &s.out(), &[], &["calib/0000.txt", "no calibration file"]);
    eprintln!("missing: {line}");

    std::fs::write(&calib, good.replacen(&p2, &replace_token(&p2, 1, "nan"), 1)).unwrap();
    let line = reconstruct_fails(
        &data,
        &s.out(),
        &[],
        &["calib/0000.txt:3", "P2[0]", "not a finite number"],
    );
    eprintln!("non-finite: {line}");

    std::fs::write(&calib, good.replacen(&p2, &replace_token(&p2, 1, "0"), 1)).unwrap();
    let line = reconstruct_fails(&data, &s.out(), &[], &["calib/0000.txt", "focal length"]);
    eprintln!("singular K: {line}");

    std::fs::write(&calib, good.replacen(&format!("{p2}\n"), "", 1)).unwrap();
    let line = reconstruct_fails(&data, &s.out(), &[], &["calib/0000.txt", "lacks P2"]);
    eprintln!("no P2: {line}");
}

#[test]
fn bad_labels_are_named_with_their_line() {
    let s = Scratch::new();
    let data = s.dataset();
    let labels = data.join("label_02/0000.txt");
    let good = std::fs::read_to_string(&labels).unwrap();
    let line1 = first_line(&labels);
    let fields: Vec<&str> = line1.split_whitespace().collect();
    let with_all = |changes: &[(usize, &str)]| {
        let mut f = fields.clone();
        for &(i, value) in changes {
            f[i] = value;
        }
        f.join(" ")
    };
    let with = |i: usize, value: &str| with_all(&[(i, value)]);
    let camera = ba2det_data::kitti::TrackingDataset::open(&data)
        .unwrap()
        .load_sequence("0000")
        .unwrap()
        .camera;
    let outside = format!("outside the {}×{} image", camera.width, camera.height);
    let x_out = format!("{}", camera.width + 10);
    let x_out2 = format!("{}", camera.width + 20);
    // Tracking columns: frame id type trunc occl alpha x1 y1 x2 y2 h w l x y z ry.
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        (
            "short line",
            fields[..10].join(" "),
            vec![":1:", "field `height`", "missing"],
        ),
        (
            "long line",
            format!("{line1} 0.5 7"),
            vec![":1:", "field count", "\"7\""],
        ),
        (
            "text for a number",
            with(6, "left"),
            vec![":1:", "bbox_left", "\"left\" is not a number"],
        ),
        (
            "non-finite",
            with(15, "inf"),
            vec![":1:", "field `z`", "not a finite number"],
        ),
        (
            "zero area",
            with(9, fields[7]),
            vec![":1:", "bbox_bottom", "zero area"],
        ),
        (
            "negative box size",
            with(8, "-5"),
            vec![":1:", "bbox_right", "negative size"],
        ),
        (
            "outside the image",
            with_all(&[(6, &x_out), (8, &x_out2)]),
            vec![":1:", &outside],
        ),
        (
            "negative 3D size",
            with(11, "-1.5"),
            vec![":1:", "field `width`", "not positive"],
        ),
        (
            "frame past the last image",
            with(0, "3"),
            vec![":1:", "field `frame`", "past the last image (frame 2)"],
        ),
    ];
    for (what, bad, needles) in cases {
        std::fs::write(&labels, good.replacen(&line1, &bad, 1)).unwrap();
        let mut all = vec!["label_02/0000.txt"];
        all.extend(needles);
        let line = reconstruct_fails(&data, &s.out(), &[], &all);
        eprintln!("{what}: {line}");
    }
}

#[test]
fn bad_poses_and_oxts_are_named() {
    let s = Scratch::new();
    let data = s.dataset();
    let poses = data.join("poses/0000.txt");
    let good = std::fs::read_to_string(&poses).unwrap();

    std::fs::write(&poses, good.lines().take(2).collect::<Vec<_>>().join("\n") + "\n").unwrap();
    let line = reconstruct_fails(
        &data,
        &s.out(),
        &[],
        &["poses/0000.txt", "2 pose rows", "frame 2"],
    );
    eprintln!("missing rows: {line}");

    std::fs::write(&poses, &good).unwrap();
    set_line(&poses, 1, &replace_token(&first_line(&poses), 3, "nan"));
    let line = reconstruct_fails(
        &data,
        &s.out(),
        &[],
        &["poses/0000.txt:1", "field `t0`", "not a finite"],
    );
    eprintln!("non-finite pose: {line}");

    // OXTS, read when there is no pose file.
    std::fs::remove_file(&poses).unwrap();
    let oxts = data.join("oxts/0000.txt");
    let packets: Vec<_> = (0..2)
        .map(|i| ba2det_data::kitti::OxtsPacket::at(49.0 + f64::from(i) * 1e-5, 8.4, 110.0, 0.0, 0.0, 1.0))
        .collect();
    ba2det_data::kitti::oxts::write_oxts(&oxts, &packets).unwrap();
    let line = reconstruct_fails(
        &data,
        &s.out(),
        &[],
        &["oxts/0000.txt", "2 OXTS packet rows", "frame 2"],
    );
    eprintln!("missing oxts rows: {line}");
    set_line(&oxts, 1, &replace_token(&first_line(&oxts), 0, "inf"));
    let line = reconstruct_fails(&data, &s.out(), &[], &["oxts/0000.txt:1", "not a finite"]);
    eprintln!("non-finite oxts: {line}");
}

#[test]
fn bad_configs_and_unwritable_outputs_are_named_before_any_work() {
    let s = Scratch::new();
    let data = s.dataset();
    let config = s.0.join("sfm.toml");
    std::fs::write(&config, "essential_threshold_px = 1.0\ncamera_hieght_m = 1.5\n").unwrap();
    let c = config.to_str().unwrap();
    let line = reconstruct_fails(
        &data,
        &s.out(),
        &["--config", c],
        &["sfm.toml", "line 2", "camera_hieght_m"],
    );
    eprintln!("unknown key: {line}");
    std::fs::write(&config, "essential_threshold_px = -1.0\n").unwrap();
    let line = reconstruct_fails(
        &data,
        &s.out(),
        &["--config", c],
        &["sfm.toml", "essential_threshold_px"],
    );
    eprintln!("out of range: {line}");
    std::fs::write(&config, "essential_threshold_px = \"one\"\n").unwrap();
    let line = reconstruct_fails(&data, &s.out(), &["--config", c], &["sfm.toml", "line 1"]);
    eprintln!("wrong type: {line}");

    // An output folder that cannot be made (root may write anywhere, so a file stands where a folder must go).
    let blocker = s.0.join("file");
    std::fs::write(&blocker, b"x").unwrap();
    let out = blocker.join("run");
    let line = fails(&[
        "reconstruct",
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(line.contains("file/run"), "{line}");
    eprintln!("unwritable output: {line}");
}

#[test]
fn bad_eval_inputs_are_named() {
    let s = Scratch::new();
    let data = s.dataset();
    let gt = data.join("label_02");
    let pred = s.0.join("pred/label_02");
    std::fs::create_dir_all(&pred).unwrap();
    let good = std::fs::read_to_string(gt.join("0000.txt")).unwrap();
    let line1 = good.lines().next().unwrap().to_owned();
    std::fs::write(
        pred.join("0000.txt"),
        good.replacen(&line1, &line1.replacen("Car", "kar", 1), 1),
    )
    .unwrap();
    let args = |gt: &Path, pred: &Path| {
        vec![
            "eval".to_string(),
            "--gt".into(),
            gt.to_str().unwrap().into(),
            "--pred".into(),
            pred.to_str().unwrap().into(),
        ]
    };
    let run = |a: Vec<String>| fails(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let line = run(args(&gt, &pred));
    assert!(
        line.contains("pred/label_02/0000.txt:1") && line.contains("\"kar\""),
        "{line}"
    );
    eprintln!("bad prediction line: {line}");
    let line = run(args(&s.0.join("nowhere"), &pred));
    assert!(line.contains("nowhere"), "{line}");
    eprintln!("missing ground truth: {line}");
    let json = s.0.join("file");
    std::fs::write(&json, b"x").unwrap();
    std::fs::write(pred.join("0000.txt"), &good).unwrap();
    let mut a = args(&gt, &pred);
    a.extend(["--json".into(), json.join("out.json").to_str().unwrap().into()]);
    let line = run(a);
    assert!(line.contains("file/out.json"), "{line}");
    eprintln!("unwritable --json: {line}");
}

#[test]
fn bad_checkpoints_are_named() {
    let s = Scratch::new();
    let data = s.dataset();
    let device = ba2det_train::default_device();
    let config = ba2det_model::DetectorConfig {
        input_width: 64,
        input_height: 32,
        neck_channels: 8,
        head_channels: 8,
        ..ba2det_model::DetectorConfig::default()
    };
    let ckpt = s.0.join("ckpt");
    ba2det_model::save_checkpoint(&ckpt, &config.init(&device), &config).unwrap();
    let weights = ckpt.join("model.safetensors");
    let good = std::fs::read(&weights).unwrap();
    let detect = |ckpt: &Path| {
        fails(&[
            "detect",
            "--weights",
            ckpt.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
            "--out",
            s.out().to_str().unwrap(),
        ])
    };

    std::fs::write(&weights, &good[..good.len() / 3]).unwrap();
    let line = detect(&ckpt);
    assert!(line.contains("ckpt/model.safetensors"), "{line}");
    assert!(!s.out().exists(), "partial output: {line}");
    eprintln!("corrupt weights: {line}");

    // Another network's shapes: the weights of a wider neck under this config.
    let wider = ba2det_model::DetectorConfig {
        neck_channels: 16,
        ..config.clone()
    };
    let other = s.0.join("other");
    ba2det_model::save_checkpoint(&other, &wider.init(&device), &wider).unwrap();
    std::fs::copy(other.join("model.safetensors"), &weights).unwrap();
    let line = detect(&ckpt);
    assert!(line.contains("ckpt/model.safetensors"), "{line}");
    eprintln!("another network's shapes: {line}");

    std::fs::write(&weights, &good).unwrap();
    std::fs::remove_file(ckpt.join("model.json")).unwrap();
    let line = detect(&ckpt);
    assert!(line.contains("ckpt/model.json"), "{line}");
    eprintln!("missing model.json: {line}");
}
