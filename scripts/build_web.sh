#!/usr/bin/env bash
# Builds the web app into web/dist (index.html, webgl2.js, pkg/web.js, pkg/web_bg.wasm),
# which `mapwright serve` serves at `/`. Installs the WASM target and the
# pinned wasm-bindgen CLI if they are missing. PROFILE=dev builds faster
# (bigger, slower bundle).
set -euo pipefail
cd "$(dirname "$0")/.."

profile=${PROFILE:-wasm-release}
bindgen_version=0.2.130   # must equal the wasm-bindgen crate pinned in web/Cargo.toml

if ! rustup target list --installed | grep -qx wasm32-unknown-unknown; then
  rustup target add wasm32-unknown-unknown
fi
if [ "$(wasm-bindgen --version 2>/dev/null)" != "wasm-bindgen $bindgen_version" ]; then
  # `--locked` fails against this registry (see TOOLCHAIN notes).
  cargo install wasm-bindgen-cli --version "$bindgen_version"
fi

cargo build --locked -p mapwright-web --lib --target wasm32-unknown-unknown --profile "$profile"
dir=$profile
[ "$profile" = dev ] && dir=debug
rm -rf web/dist
mkdir -p web/dist
wasm-bindgen --target web --no-typescript --out-dir web/dist/pkg --out-name web \
  "target/wasm32-unknown-unknown/$dir/mapwright_web.wasm"
cp web/index.html web/webgl2.js web/dist/
wasm=web/dist/pkg/web_bg.wasm
printf 'web bundle: %s bytes (%s gzip) in web/dist\n' "$(stat -c %s $wasm)" "$(gzip -9c $wasm | wc -c)"
