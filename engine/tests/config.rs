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
}
