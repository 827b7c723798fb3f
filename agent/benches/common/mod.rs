//! What the agent's benchmarks share: the CSV parsing baseline.

use std::hint::black_box;
use strider_agent::input::{SampleReader, Units};

/// Parses `csv` (SI units) into samples, each kept from the optimiser; how many there were.
pub(crate) fn parse_csv(csv: &[u8]) -> u64 {
    let reader = SampleReader::new(csv, Units::default()).expect("header");
    let mut count = 0u64;
    for s in reader {
        black_box(s.expect("sample"));
        count += 1;
    }
    count
}
