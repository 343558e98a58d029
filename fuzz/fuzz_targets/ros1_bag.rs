//! Fuzzes the ros1_bag reader: any bytes must read to an end or an error, never a panic.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| mapwright_fuzz::read_with_magic(b"#ROSBAG V2.0\n", data));
