//! Solver throughput: full `calibrate` (vanishing directions, Wahba starts, robust LM, rejection,
//! covariance) on System 1 data, per line solved.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use plumbline::solve::{calibrate, SolverOptions};
use plumbline::synth::{self, random_readings, Rng, SceneOptions};

fn bench_calibrate(c: &mut Criterion) {
    let camera = synth::system1_camera(true);
    let truth = synth::system1_r_ic();
    let mut group = c.benchmark_group("calibrate");
    group.sample_size(20);
    for &(views, lines) in &[(12usize, 10usize), (1000, 20)] {
        let mut rng = Rng::new(42);
        let readings = random_readings(views, 8.0, &mut rng);
        let scene = SceneOptions {
            lines_per_view: lines,
            outlier_fraction: 0.1,
            ..SceneOptions::default()
        };
        let (obs, _) = synth::synthetic_observations(&camera, &truth, &readings, &scene, 7)
            .expect("synthetic scene");
        group.throughput(Throughput::Elements((views * lines) as u64));
        group.bench_with_input(
            BenchmarkId::from_parameter(format!("{views}x{lines}")),
            &obs,
            |b, obs| b.iter(|| calibrate(&camera, obs, &SolverOptions::default()).expect("solves")),
        );
    }
    group.finish();
}

criterion_group!(benches, bench_calibrate);
criterion_main!(benches);
