//! Mapwright's web app: an egui app compiled to WASM, rendered by wgpu
//! (WebGPU, or WebGL2 where the browser has no WebGPU) and served by
//! `mapwright serve` at `/`.
//!
//! - [`model`] — the session list and a session's live map, rebuilt from the
//!   live-view frames of `mapwright-protocol`;
//! - [`map_view`] — submaps as textures at their optimised poses, the
//!   trajectory, loop closures, the robot; pan, zoom, rotate, scale bar;
//! - [`app`] — the panels: sessions, upload, map, timeline, diagnostics,
//!   downloads, behind a [`app::Backend`] so the UI runs natively in tests;
//! - [`world_cache`] — the camera, and where a world-space cache of the
//!   finished submaps lies and when it is drawn again;
//! - `gpu_layers` (WASM only) — the submaps drawn by wgpu with a shader
//!   of their own, far cheaper than egui's on a software rasteriser;
//! - `web` (WASM only) — the browser backend (fetch, WebSocket, the page's
//!   file input) and `window.mapwright_state()`, the test hook.

pub mod app;
pub mod map_view;
pub mod model;
pub mod world_cache;

#[cfg(target_arch = "wasm32")]
mod gpu_layers;
#[cfg(target_arch = "wasm32")]
mod web;
