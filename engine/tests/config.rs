//! The bundled configuration file is the built-in defaults, field for field.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use mapwright_engine::slam::SlamConfig;

#[test]
fn assets_default_config_is_the_built_in_default() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../assets/config/default.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let parsed = SlamConfig::from_toml(&text).unwrap();
    assert_eq!(
        parsed,
        SlamConfig::default(),
        "regenerate with: mapwright run LOG --out DIR && cp DIR/config.toml (keep the header)"
    );
    // Field for field: a field the file leaves out would parse to its
    // default too, and the file would no longer list every field.
    let file: toml::Table = text.parse().unwrap();
    let built_in: toml::Table = toml::to_string(&SlamConfig::default())
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(file, built_in, "the file lists every field, and no other");
}

#[test]
fn out_of_range_fusion_values_are_rejected_by_name() {
    for (line, field) in [
        ("rebase_interval_s = -1.0", "rebase_interval_s"),
        ("rebase_interval_s = inf", "rebase_interval_s"),
        ("rebase_heading_std = 0.0", "rebase_heading_std"),
        ("rebase_heading_std = nan", "rebase_heading_std"),
        (
            "process_std = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
            "process_std",
        ),
    ] {
        let text = format!("[fusion]\n{line}\n");
        let err = SlamConfig::from_toml(&text).unwrap_err();
        assert!(err.contains(field), "{line}: {err}");
    }
    for value in ["-1.0", "nan"] {
        let text = format!("[fusion.adaptive]\ngyro_spike_k = {value}\n");
        let err = SlamConfig::from_toml(&text).unwrap_err();
        assert!(err.contains("gyro_spike_k"), "{value}: {err}");
    }
    let ok = SlamConfig::from_toml("[fusion]\nrebase_interval_s = 0.0\n").unwrap();
    assert_eq!(ok.fusion.rebase_interval_s, 0.0);
}

#[test]
fn negative_or_non_finite_graph_weights_are_rejected_by_name() {
    for line in [
        "motion_covariance_weight = -1.0",
        "odometry_rotation_weight = nan",
        "matcher_translation_weight = inf",
    ] {
        let field = line.split(' ').next().unwrap_or_default();
        let err = SlamConfig::from_toml(&format!("[pose_graph]\n{line}\n")).unwrap_err();
        assert!(
            err.contains(&format!("pose_graph.{field}")),
            "{line}: {err}"
        );
    }
    let ok = SlamConfig::from_toml("[pose_graph]\nmotion_covariance_weight = 1.0\n").unwrap();
    assert_eq!(ok.pose_graph.motion_covariance_weight, 1.0);
}
