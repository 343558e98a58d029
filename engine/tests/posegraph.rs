//! The sparse optimiser on a g2o benchmark graph against an independent
//! reference: SciPy's least_squares on the same error
//! (`tests/python/tools/posegraph_reference.py` wrote the fixture).
//!
//! M3500 only for now: from the raw odometry initialisation of INTEL and
//! MITb neither SciPy (500 evaluations) nor this optimiser (200 iterations)
//! has converged, so their χ² are not yet comparable.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use mapwright_engine::graph::{g2o, optimizer};

fn reference() -> serde_json::Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/fixtures/posegraph_reference.json"
    );
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn check(name: &str) {
    let text =
        std::fs::read_to_string(common::data(&format!("posegraph-g2o/input_{name}_g2o.g2o")))
            .unwrap();
    let mut g = g2o::parse(&text).unwrap();
    let mut fixed = vec![false; g.poses.len()];
    fixed[0] = true;
    let cfg = optimizer::OptimizerConfig {
        max_iterations: 200,
        function_tolerance: 1e-14,
    };
    let s = optimizer::optimize(&mut g.poses, &fixed, &g.constraints, &cfg);
    let want = reference()[name]["chi2"].as_f64().unwrap();
    let rel = (s.chi2 - want).abs() / want;
    println!(
        "{name}: chi2 {} (reference {want}), relative difference {rel:.3e}, {} iterations",
        s.chi2, s.iterations
    );
    assert!(rel < 1e-6, "{name}: chi2 {} vs SciPy {want}", s.chi2);
}

#[test]
fn manhattan_3500_matches_scipy() {
    check("M3500");
}
