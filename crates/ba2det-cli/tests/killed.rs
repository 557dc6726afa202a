//! `ba2det-cli reconstruct` killed (SIGKILL) at a random moment and run again writes the bytes of an
//! uninterrupted run (every output is written atomically, and SfM draws no random number it does not seed), on 1
//! thread against 2.

// Helpers outside `#[test]` functions are test code too: a failed set-up should fail the test loudly.
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

const BIN: &str = env!("CARGO_BIN_EXE_ba2det-cli");

fn reconstruct(data: &Path, out: &Path, threads: usize) -> Command {
    let mut command = Command::new(BIN);
    command
        .arg("reconstruct")
        .arg("--data")
        .arg(data)
        .arg("--out")
        .arg(out)
        .env("RAYON_NUM_THREADS", threads.to_string())
        .env("RUST_LOG", "off")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    command
}

#[test]
fn a_reconstruction_killed_at_a_random_moment_and_run_again_writes_the_bytes_of_an_uninterrupted_one() {
    let dir = std::env::temp_dir().join(format!("ba2det-killed-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = dir.join("data");
    // Half KITTI's size, 30 frames: the smallest synthetic video that reconstructs (a quarter is skipped).
    ba2det_data::synth::render_and_open(&data, 1, 1, 30, 0.5).unwrap();
    let straight = dir.join("straight");
    let start = Instant::now();
    let out = reconstruct(&data, &straight, 1).output().unwrap();
    let duration = start.elapsed();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    // A seed from the clock (printed, so that a failure can be replayed with BA2DET_KILL_SEED).
    let seed: u64 = std::env::var("BA2DET_KILL_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| u64::from(start.elapsed().subsec_nanos()) ^ u64::from(std::process::id()));
    let fraction = 0.05 + 0.6 * (seed % 1000) as f64 / 1000.0;
    let killed = dir.join("killed");
    let mut child = reconstruct(&data, &killed, 2).spawn().unwrap();
    std::thread::sleep(duration.mul_f64(fraction));
    let was_running = child.try_wait().unwrap().is_none();
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    eprintln!("seed {seed}: killed after {fraction:.2} of a {duration:?} run (still running: {was_running})");
    let out = reconstruct(&data, &killed, 2).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    let folder = Path::new("reconstruction/0000");
    let files = [
        "reconstruction.json",
        "cameras.txt",
        "images.txt",
        "points3D.txt",
        "points.ply",
        "bev.png",
    ];
    for name in files {
        let a = std::fs::read(straight.join(folder).join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let b = std::fs::read(killed.join(folder).join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(a == b, "seed {seed}: {name} differs after a kill and a rerun");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
