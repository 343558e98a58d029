//! Fuzzes the live-ingest reader (a robot's WebSocket frames, the one input
//! that comes from the network as it is): any frames must read to an end or
//! an error, never a panic.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| mapwright_fuzz::read_ingest_frames(data));
