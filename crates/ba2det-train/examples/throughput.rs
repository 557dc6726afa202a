//! Throughput of the detector on the backend the workspace is built with (flex by default): FLOPs per image
//! counted from the layer shapes, forward (inference) and training (forward + backward + AdamW) images/s and
//! GFLOP/s, set against a 2048² matrix multiply measured in the same process — burn's `matmul` on the same
//! device, and faer's tuned GEMM — because absolute times on a shared machine are noise and ratios are not.
//!
//! ```text
//! cargo build --release --workspace --all-targets --locked
//! target/release/examples/throughput [--config configs/detector_cpu_synth.toml] [--threads 2] \
//!     [--variant NAME:KEY=VALUE,…]… [--rounds 3]
//! ```
//! Each `--variant NAME:KEY=VALUE,…` overrides fields of the config's `[model]` (values in TOML syntax),
//! of its `[data]` as `data.KEY`, and `fused=false` runs inference with the batch norms unfolded; without a
//! variant, the config runs as given. The old path — separate heads, batches loaded when the step needs them,
//! batch norm as its own pass — against the new:
//! `--variant 'old:shared_head=false,data.prefetch_batches=0,fused=false' --variant 'new:shared_head=true'`. Variants are timed in interleaved rounds (every variant once
//! per round) and the median round is printed, so a neighbour's load on the machine hits all of them alike.
//! burn's convolution and one convolution per head (the path before issue 22) against the default:
//! `--variant 'old:conv_algorithm="burn",head_batching="per_head"' --variant new`; `--loss-steps 20` first
//! trains each variant 20 steps from the same weights and prints their loss curves side by side.
//!
//! The training step is [`ba2det_train::training::train_step`], the one the training run takes, on batches
//! from [`ba2det_train::batcher::DetectionBatcher`] over a small synthetic dataset rendered at KITTI's image
//! size (augmentation on, images cached after their first use, as in epochs after the first). The data path is
//! timed on its own too: decoding + resizing a frame, augmenting + encoding a cached one, stacking a batch.

use std::path::PathBuf;
use std::time::Instant;

use ba2det_model::DetectorConfig;
use ba2det_train::TrainingConfig;
use ba2det_train::batcher::{DetectionBatch, DetectionBatcher, LoadedItem, for_each_batch};
use ba2det_train::training::{optimizer, train_step};
use burn::prelude::*;
use clap::Parser;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Times the detector's forward and training step against a matrix-multiply reference.
#[derive(Parser)]
struct Args {
    /// The training config whose `[model]`, `[data]` and `[optimizer]` are timed.
    #[arg(long, default_value = "configs/detector_cpu_synth.toml")]
    config: PathBuf,
    /// `NAME:KEY=VALUE,…` model overrides; repeatable (default: the config's model as it is).
    #[arg(long)]
    variant: Vec<String>,
    /// Threads of the rayon pool every backend kernel runs on (default: one per core).
    #[arg(long)]
    threads: Option<usize>,
    /// Leave glibc's allocator as it comes (freed memory handed back to the system) instead of
    /// [`ba2det_train::memory::retain_freed_memory`], as the binaries call it: the path before issue 22. The
    /// setting is the process's, so it holds for every variant of a run.
    #[arg(long)]
    free_memory: bool,
    /// Interleaved timing rounds; the median is printed.
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// Training steps per variant and round.
    #[arg(long, default_value_t = 4)]
    steps: usize,
    /// Forward passes (of one batch) per variant and round.
    #[arg(long, default_value_t = 8)]
    forwards: usize,
    /// Synthetic frames rendered for the data path (at 1242×375).
    #[arg(long, default_value_t = 16)]
    frames: usize,
    /// Before timing, train every variant this many steps from the same initial weights on the same batches
    /// and print the total loss per step side by side, with the largest relative difference to the first
    /// variant: variants that compute the same function give the same curve to rounding.
    #[arg(long, default_value_t = 0)]
    loss_steps: usize,
}

/// One variant under test: a model, a data path, and whether inference folds the batch norms.
struct Variant {
    name: String,
    model: DetectorConfig,
    data: ba2det_train::DataConfig,
    fused: bool,
}

/// `NAME:KEY=VALUE,…`: keys name `[model]` fields, `[data]` fields as `data.KEY`, and `fused=false` times
/// inference without folding the batch norms into the convolutions ([`ba2det_model::Detector::fused`]).
fn parse_variant(base_model: &toml::Table, base_data: &toml::Table, spec: &str) -> Variant {
    let (name, overrides) = spec.split_once(':').unwrap_or((spec, ""));
    let (mut model, mut data) = (base_model.clone(), base_data.clone());
    let mut fused = true;
    for pair in overrides.split(',').filter(|p| !p.trim().is_empty()) {
        let (key, value) = pair
            .split_once('=')
            .unwrap_or_else(|| panic!("--variant {spec}: `{pair}` is not KEY=VALUE"));
        let value: toml::Value = toml::from_str::<toml::Table>(&format!("v = {value}"))
            .unwrap_or_else(|e| panic!("--variant {spec}: {value}: {e}"))["v"]
            .clone();
        if key.trim() == "fused" {
            fused = value
                .as_bool()
                .unwrap_or_else(|| panic!("--variant {spec}: fused takes true or false"));
            continue;
        }
        match key.trim().strip_prefix("data.") {
            Some(key) => data.insert(key.to_string(), value),
            None => model.insert(key.trim().to_string(), value),
        };
    }
    let model: DetectorConfig = model
        .try_into()
        .unwrap_or_else(|e| panic!("--variant {spec}: {e}"));
    model
        .validate()
        .unwrap_or_else(|e| panic!("--variant {spec}: {e}"));
    let data = data
        .try_into()
        .unwrap_or_else(|e| panic!("--variant {spec}: {e}"));
    Variant {
        name: name.to_string(),
        model,
        data,
        fused,
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// GFLOP/s of burn's matmul and of faer's GEMM on 2048² f32 matrices.
fn matmul_reference(device: &Device) -> (f64, f64) {
    const N: usize = 2048;
    let flop = 2.0 * (N * N * N) as f64;
    let distribution = burn::tensor::Distribution::Normal(0.0, 1.0);
    let a = Tensor::<2>::random([N, N], distribution, device);
    let b = Tensor::<2>::random([N, N], distribution, device);
    let time_burn = || {
        let start = Instant::now();
        let c = a.clone().matmul(b.clone());
        let _ = c.into_data(); // waits for the result on asynchronous backends
        start.elapsed().as_secs_f64()
    };
    time_burn();
    let burn = flop / median((0..5).map(|_| time_burn()).collect());

    let fa = faer::Mat::<f32>::from_fn(N, N, |i, j| ((i * 7 + j * 13) % 17) as f32 / 17.0);
    let fb = faer::Mat::<f32>::from_fn(N, N, |i, j| ((i * 5 + j * 11) % 19) as f32 / 19.0);
    let mut fc = faer::Mat::<f32>::zeros(N, N);
    let mut time_faer = || {
        let start = Instant::now();
        faer::linalg::matmul::matmul(
            fc.as_mut(),
            faer::Accum::Replace,
            fa.as_ref(),
            fb.as_ref(),
            1.0,
            faer::Par::rayon(0),
        );
        start.elapsed().as_secs_f64()
    };
    time_faer();
    let faer = flop / median((0..5).map(|_| time_faer()).collect());
    (burn, faer)
}

fn main() {
    let args = Args::parse();
    let retained = !args.free_memory && ba2det_train::memory::retain_freed_memory();
    if let Some(threads) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()
            .unwrap_or_else(|e| panic!("rayon pool of {threads} threads: {e}"));
    }
    let name = args.config.display();
    let text = std::fs::read_to_string(&args.config).unwrap_or_else(|e| panic!("{name}: {e}"));
    let config: TrainingConfig = toml::from_str(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
    let raw: toml::Table = toml::from_str(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
    let table = |name: &str| match raw.get(name) {
        Some(toml::Value::Table(t)) => t.clone(),
        _ => toml::Table::new(),
    };
    let (base_model, base_data) = (table("model"), table("data"));
    let variants: Vec<Variant> = if args.variant.is_empty() {
        vec![parse_variant(&base_model, &base_data, "config")]
    } else {
        args.variant
            .iter()
            .map(|s| parse_variant(&base_model, &base_data, s))
            .collect()
    };
    let batch_size = config.data.batch_size;
    let device = Device::default();
    let train_device = device.clone().autodiff();
    println!(
        "backend {device:?}, {} rayon threads, batch {batch_size}, {} rounds (median printed), freed memory {}",
        rayon::current_num_threads(),
        args.rounds,
        if retained {
            "kept (glibc mallopt)"
        } else {
            "returned (allocator as it comes)"
        }
    );

    // The data path, on frames rendered at KITTI's size.
    let dir = std::env::temp_dir().join(format!("ba2det-throughput-{}", std::process::id()));
    let dataset = ba2det_data::synth::render_and_open(&dir, 1, 1, args.frames, 1.0)
        .unwrap_or_else(|e| panic!("rendering the synthetic frames under {}: {e}", dir.display()));
    let frames = ba2det_train::DetectionDataset::from_tracking(&dataset, &dataset.sequence_names(), 1, false)
        .unwrap_or_else(|e| panic!("{e}"));
    let items = frames.items();
    let load = |batcher: &DetectionBatcher, i: usize, seed: u64| -> LoadedItem {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        batcher
            .load(&items[i % items.len()], Some(&mut rng))
            .unwrap_or_else(|e| panic!("{e}"))
    };
    {
        let batcher = DetectionBatcher::new(variants[0].model.clone(), config.data.clone());
        let start = Instant::now();
        for i in 0..items.len() {
            load(&batcher, i, i as u64);
        }
        let cold = start.elapsed().as_secs_f64() / items.len() as f64;
        let start = Instant::now();
        let loaded: Vec<LoadedItem> = (0..items.len())
            .map(|i| load(&batcher, i, 99 + i as u64))
            .collect();
        let warm = start.elapsed().as_secs_f64() / items.len() as f64;
        let start = Instant::now();
        for chunk in loaded.chunks(batch_size) {
            let _ = batcher.batch(chunk, &train_device);
        }
        let stack = start.elapsed().as_secs_f64() / items.len() as f64;
        let (w, h) = (items[0].camera.width, items[0].camera.height);
        println!(
            "data path per image (one thread): decode + resize {w}x{h} -> {}x{} {:.1} ms; augment + encode \
             (cached image) {:.2} ms; stacking into a batch {:.2} ms",
            variants[0].model.input_width,
            variants[0].model.input_height,
            1e3 * cold,
            1e3 * warm,
            1e3 * stack
        );
    }

    let (burn_mm, faer_mm) = matmul_reference(&device);
    println!("matmul 2048² f32: burn {burn_mm:.1e} FLOP/s, faer {faer_mm:.1e} FLOP/s");

    struct Timing {
        forward: Vec<f64>,
        train: Vec<f64>,
        looped: Vec<f64>,
    }
    let mut timings: Vec<Timing> = variants
        .iter()
        .map(|_| Timing {
            forward: Vec::new(),
            train: Vec::new(),
            looped: Vec::new(),
        })
        .collect();
    let batchers: Vec<DetectionBatcher> = variants
        .iter()
        .map(|v| DetectionBatcher::new(v.model.clone(), v.data.clone()))
        .collect();
    let batches: Vec<Vec<DetectionBatch>> = batchers
        .iter()
        .map(|b| {
            (0..2)
                .map(|k| {
                    let loaded: Vec<LoadedItem> = (0..batch_size)
                        .map(|i| load(b, k * batch_size + i, (k * batch_size + i) as u64))
                        .collect();
                    b.batch(&loaded, &train_device).unwrap_or_else(|e| panic!("{e}"))
                })
                .collect()
        })
        .collect();
    let mut models: Vec<Option<ba2det_model::Detector>> = variants
        .iter()
        .map(|v| {
            train_device.seed(config.seed);
            Some(v.model.init(&train_device))
        })
        .collect();
    let mut optims: Vec<_> = variants.iter().map(|_| optimizer(&config.optimizer)).collect();
    let lr = config.optimizer.learning_rate;
    if args.loss_steps > 0 {
        // Fresh models and optimisers from the same seed, so that the timed ones below are untouched.
        let curves: Vec<Vec<f64>> = variants
            .iter()
            .enumerate()
            .map(|(k, v)| {
                train_device.seed(config.seed);
                let mut model = v.model.init(&train_device);
                let mut optim = optimizer(&config.optimizer);
                let mut curve = Vec::with_capacity(args.loss_steps);
                for s in 0..args.loss_steps {
                    let values;
                    (model, values) = train_step(model, &mut optim, &batches[k][s % 2], &v.model, lr);
                    curve.push(values[0]);
                }
                curve
            })
            .collect();
        let names: Vec<&str> = variants.iter().map(|v| v.name.as_str()).collect();
        println!(
            "total loss per step (same initial weights and batches): {}",
            names.join(" | ")
        );
        let mut largest = vec![0.0f64; variants.len()];
        for s in 0..args.loss_steps {
            let row: Vec<String> = curves.iter().map(|c| format!("{:.6}", c[s])).collect();
            println!("step {:>3}: {}", s + 1, row.join(" | "));
            for (k, c) in curves.iter().enumerate() {
                largest[k] = largest[k].max((c[s] - curves[0][s]).abs() / curves[0][s].abs().max(1e-12));
            }
        }
        for (v, d) in variants.iter().zip(&largest).skip(1) {
            println!(
                "{}: largest relative loss difference to {} over {} steps {d:.2e}",
                v.name, names[0], args.loss_steps
            );
        }
    }
    for round in 0..=args.rounds {
        for (k, v) in variants.iter().enumerate() {
            // Forward on the plain device (what inference runs), on one batch.
            let plain = models[k]
                .as_ref()
                .unwrap_or_else(|| unreachable!("models are put back"))
                .valid();
            let inference = if v.fused { plain.fused() } else { plain };
            let images = batches[k][0].images.clone().inner();
            let cameras = &batches[k][0].cameras;
            let forwards = if round == 0 { 1 } else { args.forwards };
            let start = Instant::now();
            for _ in 0..forwards {
                let out = inference.forward(images.clone(), cameras);
                let _ = out.heatmap.into_data();
            }
            let forward = start.elapsed().as_secs_f64() / (forwards * batch_size) as f64;

            let steps = if round == 0 { 1 } else { args.steps };
            let mut model = models[k]
                .take()
                .unwrap_or_else(|| unreachable!("models are put back"));
            let start = Instant::now();
            for s in 0..steps {
                let values;
                (model, values) = train_step(model, &mut optims[k], &batches[k][s % 2], &v.model, lr);
                assert!(
                    values.iter().all(|x| x.is_finite()),
                    "{}: loss {values:?}",
                    v.name
                );
            }
            let train = start.elapsed().as_secs_f64() / (steps * batch_size) as f64;

            // The training loop's own path: load (cached images), stack, step, with the variant's prefetch.
            let order: Vec<usize> = (0..steps * batch_size).map(|i| i % items.len()).collect();
            let mut current = Some(model);
            let start = Instant::now();
            for_each_batch(
                &batchers[k],
                items,
                &order,
                batch_size,
                v.data.prefetch_batches,
                &|i| 1000 + i as u64,
                |results| {
                    let loaded: Vec<LoadedItem> = results
                        .into_iter()
                        .map(|r| r.unwrap_or_else(|e| panic!("{e}")))
                        .collect();
                    let batch = batchers[k].batch(&loaded, &train_device)?;
                    let taken = current.take().unwrap_or_else(|| unreachable!("put back"));
                    current = Some(train_step(taken, &mut optims[k], &batch, &v.model, lr).0);
                    Ok(true)
                },
            )
            .unwrap_or_else(|e| panic!("{e}"));
            let looped = start.elapsed().as_secs_f64() / order.len() as f64;
            models[k] = current;
            if round > 0 {
                timings[k].forward.push(forward);
                timings[k].train.push(train);
                timings[k].looped.push(looped);
            }
        }
    }
    println!(
        "{:<12} {:>9} {:>9} | {:>9} {:>8} {:>6} | {:>10} {:>8} {:>6} | {:>10}",
        "variant",
        "params",
        "GFLOP/im",
        "fwd im/s",
        "GFLOP/s",
        "% mm",
        "step im/s",
        "GFLOP/s",
        "% mm",
        "loop im/s"
    );
    let mut first: Option<[f64; 3]> = None;
    for (v, t) in variants.iter().zip(&timings) {
        let flops = v.model.forward_flops() as f64;
        let params = v.model.init(&device).num_params();
        let rates = [&t.forward, &t.train, &t.looped].map(|x| 1.0 / median(x.clone()));
        let (fwd_rate, train_rate) = (rates[0] * flops, 3.0 * rates[1] * flops);
        println!(
            "{:<12} {:>9} {:>9.3} | {:>9.1} {:>8.1} {:>5.0}% | {:>10.2} {:>8.1} {:>5.0}% | {:>10.2}",
            v.name,
            params,
            flops / 1e9,
            rates[0],
            fwd_rate / 1e9,
            100.0 * fwd_rate / burn_mm,
            rates[1],
            train_rate / 1e9,
            100.0 * train_rate / burn_mm,
            rates[2]
        );
        match first {
            None => first = Some(rates),
            Some(r0) => println!(
                "{:<12} x{:.2} forward, x{:.2} step, x{:.2} loop (images/s relative to {})",
                "",
                rates[0] / r0[0],
                rates[1] / r0[1],
                rates[2] / r0[2],
                variants[0].name
            ),
        }
    }
    println!(
        "(step: forward + backward + AdamW on a prepared batch; loop: the same with loading, augmenting and \
         stacking each batch; training GFLOP/s counts 3x the forward FLOPs; % mm: share of burn's 2048² \
         matmul; faer's GEMM runs at {:.0}% of burn's)",
        100.0 * faer_mm / burn_mm
    );
    let _ = std::fs::remove_dir_all(&dir);
}
