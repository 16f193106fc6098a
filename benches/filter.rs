//! Criterion benchmark of one separation-filter step (centralised): on a hovering grid of 50
//! agents 1 m apart (the flight loop's common case: nothing near, the law's command sent) and
//! on the densest tick of a crossing scene (every agent of a circle swapping through the
//! centre, the scenes of `cfbridge bench filter`). Targets: 4 agents p50 <= 20 us, 50 agents
//! p99 <= 1 ms.

use cfbridge::bench::crossing_scenes;
use cfbridge::law::DroneState;
use cfbridge::separation::{Filter, Outcome, Scene, Separation};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;

fn filter_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("filter_step");
    let n = 50;
    let grid: Vec<DroneState> = (0..n)
        .map(|k| DroneState {
            p: Vector3::new((k % 7) as f64, (k / 7) as f64, 1.0),
            v: Vector3::zeros(),
        })
        .collect();
    let u = vec![Vector3::new(0.1, 0.0, 0.0); n];
    let goals: Vec<Vector3<f64>> = grid.iter().map(|s| s.p).collect();
    let controlled = vec![true; n];
    let (mut filter, mut out) = (Filter::new(Separation::default()), Outcome::default());
    group.bench_function("hover_grid/50", |b| {
        b.iter(|| {
            let scene = Scene::agents_only(&grid, &controlled, &u, &goals);
            filter.apply(&scene, &mut out)
        })
    });
    for n in [4, 50] {
        // The tick where the filter changes the most commands.
        let scenes = crossing_scenes(n, 10.0);
        let controlled = vec![true; n];
        let densest = scenes
            .iter()
            .max_by_key(|(states, u_law, goals)| {
                let scene = Scene::agents_only(states, &controlled, u_law, goals);
                filter.apply(&scene, &mut out);
                out.active.len()
            })
            .expect("scenes");
        let (states, u_law, goals) = densest;
        group.bench_with_input(BenchmarkId::new("densest_crossing", n), &n, |b, _| {
            b.iter(|| {
                let scene = Scene::agents_only(states, &controlled, u_law, goals);
                filter.apply(&scene, &mut out)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, filter_step);
criterion_main!(benches);
