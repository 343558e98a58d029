//! One filter step of the AUKF and the UKF: a prediction followed by a
//! measurement update, as `fuse` and the SLAM motion model run it (target:
//! ≤ 20 µs in release, so fusion at 1 kHz costs nothing next to scan
//! matching). `cargo bench -p mapwright-engine --bench fusion`.

#![allow(missing_docs)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use mapwright_engine::fusion::ukf::{Ukf, UkfConfig};

fn step(c: &mut Criterion) {
    for (name, make) in [
        ("ukf", Ukf::new as fn(UkfConfig) -> Ukf),
        ("aukf", Ukf::adaptive as fn(UkfConfig) -> Ukf),
    ] {
        let mut f = make(UkfConfig::default());
        let mut i = 0u64;
        c.bench_function(&format!("{name} predict + odometry update"), |b| {
            b.iter(|| {
                i += 1;
                // A gentle curve at 1 m/s sampled at 100 Hz.
                let w = 0.2 * ((i % 1000) as f64 * 1e-3).sin();
                f.predict(black_box(0.01), Some(w));
                black_box(f.update_odometry(1.0, w))
            })
        });
        let mut f = make(UkfConfig::default());
        let mut t = 0.0;
        c.bench_function(&format!("{name} predict + pose update"), |b| {
            b.iter(|| {
                t += 0.01;
                f.predict(black_box(0.01), Some(0.0));
                black_box(f.update_pose(t, 0.0, 0.0))
            })
        });
    }
}

criterion_group!(benches, step);
criterion_main!(benches);
