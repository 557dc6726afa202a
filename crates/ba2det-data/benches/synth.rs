//! Rendering speed of the synthetic generator: one frame (image, id buffer and labels) of the urban scene at
//! KITTI size and half size, and of the traffic jam (more vehicles, most of them close) at KITTI size, PNG
//! encoding excluded. `cargo bench -p ba2det-data --bench synth`.

use ba2det_data::synth::{SceneKind, SequenceGenerator, SynthConfig};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

fn render(c: &mut Criterion) {
    let mut group = c.benchmark_group("synth_render_frame");
    group.sample_size(20);
    for (name, scene, scale) in [
        ("urban", SceneKind::Urban, 0.5),
        ("urban", SceneKind::Urban, 1.0),
        ("traffic_jam", SceneKind::TrafficJam, 1.0),
    ] {
        let config = SynthConfig {
            scene,
            frames: 40,
            scale,
            ..SynthConfig::default()
        };
        let Ok(generator) = SequenceGenerator::new(&config, 0) else {
            return;
        };
        let mut frame = 0;
        group.bench_with_input(BenchmarkId::new(name, scale), &scale, |b, _| {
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
