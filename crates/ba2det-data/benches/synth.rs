//! Rendering speed of the synthetic generator: one frame (image, id buffer and labels) at KITTI size and half
//! size, PNG encoding excluded. `cargo bench -p ba2det-data --bench synth`.

use ba2det_data::synth::{SequenceGenerator, SynthConfig};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

fn render(c: &mut Criterion) {
    let mut group = c.benchmark_group("synth_render_frame");
    group.sample_size(20);
    for scale in [0.5, 1.0] {
        let config = SynthConfig {
            frames: 40,
            scale,
            ..SynthConfig::default()
        };
        let Ok(generator) = SequenceGenerator::new(&config, 0) else {
            return;
        };
        let mut frame = 0;
        group.bench_with_input(BenchmarkId::from_parameter(scale), &scale, |b, _| {
            b.iter(|| {
                frame = (frame + 7) % 40;
                generator
                    .render_frame(frame)
                    .map(|f| f.objects.len())
                    .unwrap_or(0)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, render);
criterion_main!(benches);
