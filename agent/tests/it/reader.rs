//! The CSV reader under input it was not made for: arbitrary bytes, rows of awkward
//! tokens (NaN, infinities, overflowing exponents, empty fields, quotes, text), times out
//! of order, a line without end, millions of blank lines. It never panics, every sample it
//! returns is finite with increasing time, and it holds no more than a line in memory.

use proptest::prelude::*;
use std::io::Read;
use strider_agent::input::{InputError, MAX_LINE_BYTES, SampleReader, Units};

const HEADER: &str = "t_s,ax,ay,az,gx,gy,gz,mx,my,mz\n";

/// Reads `bytes` to the end or to the first error; checks every sample.
fn read(bytes: &[u8], units: Units) -> Result<usize, TestCaseError> {
    let Ok(reader) = SampleReader::new(bytes, units) else {
        return Ok(0);
    };
    let mut last_t = f64::NEG_INFINITY;
    let mut n = 0;
    for sample in reader {
        match sample {
            Ok(s) => {
                let values = [s.accel().as_slice(), s.gyro().as_slice()].concat();
                prop_assert!(s.t_s().is_finite() && values.iter().all(|v| v.is_finite()));
                prop_assert!(s.mag().is_none_or(|m| m.iter().all(|v| v.is_finite())));
                prop_assert!(s.t_s() > last_t, "time increases");
                last_t = s.t_s();
                n += 1;
            }
            Err(e) => {
                // an error names its line (or says what is wrong with the whole input)
                let said = e.to_string();
                prop_assert!(!said.is_empty());
                break;
            }
        }
    }
    Ok(n)
}

fn token() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => any::<f64>().prop_map(|v| v.to_string()),
        2 => (-1e3..1e3f64).prop_map(|v| format!("{v:.6}")),
        1 => prop::sample::select(vec![
            "nan", "NaN", "inf", "-inf", "infinity", "1e308", "-1e308", "1e309", "1e-400",
            "-0", "0x10", "", " ", "\"1.0\"", "\"", "1,0", "abc", "1e", "--1", "+5",
            "99999999999999999999999999999", "\u{feff}1", "١",
        ])
        .prop_map(str::to_owned),
    ]
}

fn units() -> impl Strategy<Value = Units> {
    use strider_agent::input::{AccelUnit, GyroUnit};
    (any::<bool>(), any::<bool>()).prop_map(|(g, d)| Units {
        accel: if g {
            AccelUnit::StandardGravity
        } else {
            AccelUnit::MetresPerSecondSquared
        },
        gyro: if d {
            GyroUnit::DegreesPerSecond
        } else {
            GyroUnit::RadiansPerSecond
        },
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2048), header in any::<bool>(), units in units()) {
        let input = if header { [HEADER.as_bytes(), &bytes].concat() } else { bytes };
        read(&input, units)?;
    }

    #[test]
    fn rows_of_awkward_tokens_never_panic(rows in prop::collection::vec(prop::collection::vec(token(), 0..12), 0..40), units in units()) {
        let mut input = HEADER.to_owned();
        for row in rows {
            input.push_str(&row.join(","));
            input.push('\n');
        }
        read(input.as_bytes(), units)?;
    }
}

/// An endless stream of one byte.
struct Endless(u8, u64);

impl Read for Endless {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        buf.fill(self.0);
        self.1 += buf.len() as u64;
        Ok(buf.len())
    }
}

#[test]
fn a_line_without_end_is_refused_at_the_limit_not_held() {
    let mut endless = Endless(b'7', 0);
    let input = std::io::Read::chain(HEADER.as_bytes(), &mut endless);
    let mut reader = SampleReader::new(input, Units::default()).expect("the header");
    match reader.next_sample() {
        Err(InputError::LineTooLong { line: 2 }) => {}
        other => panic!("expected line 2 too long, got {other:?}"),
    }
    assert!(
        endless.1 <= 2 * MAX_LINE_BYTES as u64 + (1 << 16),
        "read {} bytes of a line",
        endless.1
    );
    // and in the header itself
    let e = SampleReader::new(Endless(b'a', 0), Units::default()).err();
    assert!(
        matches!(e, Some(InputError::LineTooLong { line: 1 })),
        "{e:?}"
    );
}

#[test]
fn millions_of_blank_lines_are_passed_over_without_recursion() {
    let mut input = HEADER.as_bytes().to_vec();
    input.extend(std::iter::repeat_n(b'\n', 5_000_000));
    input.extend(b"1.0,0,0,-9.8,0,0,0,0.2,0,0.4\n");
    let mut reader = SampleReader::new(&input[..], Units::default()).expect("the header");
    let s = reader.next_sample().expect("a sample").expect("one");
    assert_eq!(s.t_s(), 1.0);
    assert!(reader.next_sample().expect("the end").is_none());
}
