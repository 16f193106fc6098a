//! Criterion benchmark of one law step, spatial grid against the direct double sum, for
//! 4 to 10 000 drones at about one drone per 0.5 m^3 (the scenes of `cfbridge bench law`).
//! Targets: 10 drones <= 10 us, 1000 drones <= 1 ms, grid >= 10x the direct sum at 1000.

use std::time::Duration;

use cfbridge::bench::{LAW_SIZES, LawScene};
use cfbridge::law::Workspace;
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

fn law_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("law_step");
    for n in LAW_SIZES {
        let scene = LawScene::new(n, 1);
        let snap = scene.snapshot(1.0);
        let mut ws = Workspace::new();
        let mut out = Vec::with_capacity(n);
        if n >= 1000 {
            group
                .sample_size(10)
                .measurement_time(Duration::from_secs(3));
        }
        group.bench_with_input(BenchmarkId::new("grid", n), &n, |b, _| {
            b.iter(|| scene.law.inputs(&snap, &mut ws, &mut out).unwrap())
        });
        group.bench_with_input(BenchmarkId::new("direct", n), &n, |b, _| {
            b.iter(|| scene.law.inputs_direct(&snap, &mut ws, &mut out).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, law_step);
criterion_main!(benches);
