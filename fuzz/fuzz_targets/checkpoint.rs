#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| vidm_fuzz::checkpoint(data));
