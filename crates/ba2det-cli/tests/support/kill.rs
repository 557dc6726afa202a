//! Shared by the kill tests of `ba2det-cli` and `ba2det-train` (`#[path]`-included): kill a real process
//! (SIGKILL) at random moments, run it again, and compare every file it wrote with an uninterrupted run's.
//!
//! The seed of the moments is printed; `BA2DET_KILL_SEED=N` replays a failure.
//!
//! What is compared: every file under the output folder, byte for byte, except that in JSON files the fields
//! that describe the invocation rather than its results are removed first ([`INVOCATION_KEYS`]: wall-clock
//! times and what an invocation reused), in the demo's `report.md` its wall-time lines (`Made by … in N s`,
//! the table under `## Wall time per step`) are removed, and in text files the output folder's own path is
//! replaced by `OUT` (two runs into two folders name their own). No temporary file (`*.tmp`) may be left in
//! either.

// Helpers outside `#[test]` functions are test code too: a failed set-up should fail the test loudly.
#![allow(clippy::unwrap_used, dead_code)]

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// JSON keys removed before comparing: they say how long an invocation took or what it found already done,
/// which an interrupted and resumed run reports differently by design. A key matches when it equals one of
/// these or ends with `_` and one of them (`relabel_seconds`, `sequences_reused`, `tracking_s`).
pub const INVOCATION_KEYS: [&str; 7] = [
    "s",
    "seconds",
    "per_second",
    "reused",
    "timings",
    "cached_reconstructions",
    "learner",
];

fn is_invocation_key(key: &str) -> bool {
    INVOCATION_KEYS
        .iter()
        .any(|k| key == *k || key.ends_with(&format!("_{k}")))
}

fn strip(value: &mut serde_json::Value) {
    match value {
        serde_json::Value::Object(map) => {
            map.retain(|k, _| !is_invocation_key(k));
            map.values_mut().for_each(strip);
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(strip),
        _ => {}
    }
}

/// Every file under `root` (path relative to it → normalised bytes, see the module docs); panics on a
/// temporary file.
pub fn tree(root: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut files = BTreeMap::new();
    let root_text = root.display().to_string();
    let mut folders = vec![root.to_path_buf()];
    while let Some(folder) = folders.pop() {
        for entry in std::fs::read_dir(&folder).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                folders.push(path);
                continue;
            }
            let name = path.strip_prefix(root).unwrap().display().to_string();
            assert!(
                !name.ends_with(".tmp"),
                "a temporary file is left: {}",
                path.display()
            );
            let bytes = std::fs::read(&path).unwrap();
            let bytes = match std::str::from_utf8(&bytes) {
                Ok(text) => {
                    let text = text.replace(&root_text, "OUT");
                    if name.ends_with(".json") {
                        let mut value: serde_json::Value =
                            serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                        strip(&mut value);
                        serde_json::to_vec_pretty(&value).unwrap()
                    } else if name.ends_with(".md") {
                        let kept = text.split("## Wall time per step").next().unwrap_or_default();
                        kept.lines()
                            .filter(|l| !l.starts_with("Made by "))
                            .collect::<Vec<_>>()
                            .join("\n")
                            .into_bytes()
                    } else {
                        text.into_bytes()
                    }
                }
                Err(_) => bytes,
            };
            files.insert(name, bytes);
        }
    }
    files
}

/// Asserts that `a` and `b` hold the same files with the same (normalised) bytes, naming the first that differ.
pub fn assert_same_trees(seed: u64, what: &str, a: &Path, b: &Path) {
    let (ta, tb) = (tree(a), tree(b));
    let names_a: Vec<&String> = ta.keys().collect();
    let names_b: Vec<&String> = tb.keys().collect();
    assert!(
        names_a == names_b,
        "seed {seed}: {what}: other files after a kill and a rerun:\nonly uninterrupted: {:?}\nonly killed: {:?}",
        names_a
            .iter()
            .filter(|n| !tb.contains_key(**n))
            .collect::<Vec<_>>(),
        names_b
            .iter()
            .filter(|n| !ta.contains_key(**n))
            .collect::<Vec<_>>()
    );
    let differ: Vec<&String> = ta.keys().filter(|n| ta[*n] != tb[*n]).collect();
    if let Some(first) = differ.first() {
        let show = |t: &BTreeMap<String, Vec<u8>>| {
            String::from_utf8_lossy(&t[*first])
                .chars()
                .take(3000)
                .collect::<String>()
        };
        panic!(
            "seed {seed}: {what}: {} of {} files differ after a kill and a rerun: {differ:?}\nfirst, uninterrupted:\n{}\nkilled:\n{}",
            differ.len(),
            ta.len(),
            show(&ta),
            show(&tb)
        );
    }
    eprintln!("seed {seed}: {what}: the {} files are the same", ta.len());
}

/// The seed of the kill moments: `BA2DET_KILL_SEED`, else one from the clock (printed by the callers).
pub fn kill_seed() -> u64 {
    std::env::var("BA2DET_KILL_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap_or_default();
            u64::from(now.subsec_nanos()) ^ u64::from(std::process::id()) ^ now.as_secs()
        })
}

/// A number in [0, 1) from `seed` and `i` (SplitMix64), so that a seed replays every moment.
pub fn uniform(seed: u64, i: u64) -> f64 {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15u64.wrapping_mul(i + 1));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// Runs `command()` to the end and returns how long it took; panics with its stderr when it fails.
pub fn run_to_end(what: &str, command: &mut Command) -> Duration {
    let start = Instant::now();
    let out = command.output().unwrap();
    assert!(
        out.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    start.elapsed()
}

/// Starts `command()` `kills` times and kills each (SIGKILL) after a random fraction (5–60 %, the first 5–30 %:
/// the kill runs use 2 threads, the uninterrupted run that measured `duration` 1) of `duration`, then runs `command()` to the
/// end. Panics when no start was still running at its kill (the test would show nothing).
pub fn kill_and_rerun(
    what: &str,
    seed: u64,
    kills: usize,
    duration: Duration,
    command: &dyn Fn() -> Command,
) -> usize {
    let mut killed = 0;
    for i in 0..kills {
        // The first start must be killed for the test to show anything, and on 2 threads it may run twice as
        // fast as the measured 1-thread run (or faster when the machine quietens): it gets 5–30 %.
        let spread = if i == 0 { 0.25 } else { 0.55 };
        let fraction = 0.05 + spread * uniform(seed, i as u64);
        let mut child = command().spawn().unwrap();
        std::thread::sleep(duration.mul_f64(fraction));
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap(); // SIGKILL
            killed += 1;
        }
        child.wait().unwrap();
        eprintln!("seed {seed}: {what}: start {i} killed after {fraction:.2} of {duration:?}");
    }
    assert!(
        killed > 0,
        "seed {seed}: {what}: every start had finished before its kill"
    );
    run_to_end(what, &mut command());
    killed
}
