//! Times burn's `conv2d` against [`ba2det_model::conv::conv2d_im2col`] (`i2c`) and the GEMM kernels of
//! [`ba2det_model::gemm_conv`] (`gemm`, on flex) on the CPU benchmark detector's layer shapes (batch 8, 384×128
//! input): forward alone and forward + backward (gradients of input and weight), interleaved, median of the
//! rounds; `x` columns are burn's time over the other's (above 1: faster than burn).
//!
//! ```text
//! target/release/examples/conv_paths [--threads 2] [--rounds 5]
//! ```

use std::time::Instant;

use ba2det_model::conv::{ConvAlgorithm, conv2d_by};
use burn::prelude::*;
use burn::tensor::Distribution;
use clap::Parser;

/// Times the two convolution paths per layer shape.
#[derive(Parser)]
struct Args {
    /// Threads of the rayon pool (default: one per core).
    #[arg(long)]
    threads: Option<usize>,
    /// Interleaved rounds; the median is printed.
    #[arg(long, default_value_t = 5)]
    rounds: usize,
    /// Batch size.
    #[arg(long, default_value_t = 8)]
    batch: usize,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args = Args::parse();
    if let Some(threads) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()
            .unwrap_or_else(|e| panic!("rayon pool of {threads} threads: {e}"));
    }
    // (name, c_in, c_out, kernel, stride, input height, input width)
    let layers: [(&str, usize, usize, usize, usize, usize, usize); 11] = [
        ("stem 3>16 s2", 3, 16, 3, 2, 128, 384),
        ("s1a 16>32 s2", 16, 32, 3, 2, 64, 192),
        ("s1b 32>32", 32, 32, 3, 1, 32, 96),
        ("s2a 32>64 s2", 32, 64, 3, 2, 32, 96),
        ("s2b 64>64", 64, 64, 3, 1, 16, 48),
        ("s3b 128>128", 128, 128, 3, 1, 8, 24),
        ("smooth 64>64", 64, 64, 3, 1, 32, 96),
        ("head 66>32", 66, 32, 3, 1, 32, 96),
        ("heads 66>192", 66, 192, 3, 1, 32, 96),
        ("lat 32>64 1x1", 32, 64, 1, 1, 32, 96),
        ("out 32>12 1x1", 32, 12, 1, 1, 32, 96),
    ];
    let device = Device::default();
    let train = device.clone().autodiff();
    let algorithms = [ConvAlgorithm::Burn, ConvAlgorithm::Im2col, ConvAlgorithm::Gemm];
    println!(
        "{} rayon threads, batch {}, median of {} rounds (ms)",
        rayon::current_num_threads(),
        args.batch,
        args.rounds
    );
    println!(
        "{:<15} {:>9} {:>9} {:>5} {:>9} {:>5} | {:>9} {:>9} {:>5} {:>9} {:>5}",
        "layer", "fwd burn", "fwd i2c", "x", "fwd gemm", "x", "f+b burn", "f+b i2c", "x", "f+b gemm", "x"
    );
    for (name, c_in, c_out, k, stride, h, w) in layers {
        let pad = k / 2;
        let x = Tensor::<4>::random([args.batch, c_in, h, w], Distribution::Normal(0.0, 1.0), &device);
        let weight = Tensor::<4>::random([c_out, c_in, k, k], Distribution::Normal(0.0, 0.1), &device);
        let mut fwd = [Vec::new(), Vec::new(), Vec::new()];
        let mut both = [Vec::new(), Vec::new(), Vec::new()];
        for round in 0..=args.rounds {
            for (a, &algorithm) in algorithms.iter().enumerate() {
                let start = Instant::now();
                let y = conv2d_by(algorithm, x.clone(), weight.clone(), None, stride, pad);
                let _ = y.into_data();
                let t_fwd = start.elapsed().as_secs_f64();

                let xt = Tensor::<4>::from_data(x.to_data(), &train).set_require_grad(true);
                let wt = Tensor::<4>::from_data(weight.to_data(), &train).set_require_grad(true);
                let start = Instant::now();
                let y = conv2d_by(algorithm, xt.clone(), wt.clone(), None, stride, pad);
                let grads = (y.clone() * y).sum().backward();
                let gx = xt
                    .grad(&grads)
                    .unwrap_or_else(|| unreachable!("x requires its gradient"));
                let gw = wt
                    .grad(&grads)
                    .unwrap_or_else(|| unreachable!("w requires its gradient"));
                let _ = (gx.into_data(), gw.into_data());
                let t_both = start.elapsed().as_secs_f64();
                if round > 0 {
                    fwd[a].push(t_fwd);
                    both[a].push(t_both);
                }
            }
        }
        let [f0, f1, f2] = fwd.map(|v| 1e3 * median(v));
        let [b0, b1, b2] = both.map(|v| 1e3 * median(v));
        println!(
            "{name:<15} {f0:>9.2} {f1:>9.2} {:>5.2} {f2:>9.2} {:>5.2} | {b0:>9.2} {b1:>9.2} {:>5.2} {b2:>9.2} {:>5.2}",
            f0 / f1,
            f0 / f2,
            b0 / b1,
            b0 / b2
        );
    }
}
