//! Reading IMU recordings: CSV with header `t_s,ax,ay,az,gx,gy,gz[,mx,my,mz]`, parsed once
//! into validated [`Sample`]s, with errors that name the line and what was expected.

use nalgebra::Vector3;
use std::io::Read;
use strider_tracker::Sample;

/// Units of the accelerometer columns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AccelUnit {
    /// Metres per second squared.
    #[value(name = "m/s2", alias = "m/s^2")]
    MetresPerSecondSquared,
    /// Standard gravities (9.80665 m/s^2).
    #[value(name = "g")]
    StandardGravity,
}

/// Units of the gyroscope columns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum GyroUnit {
    /// Radians per second.
    #[value(name = "rad/s")]
    RadiansPerSecond,
    /// Degrees per second.
    #[value(name = "deg/s")]
    DegreesPerSecond,
}

/// Units of the input's columns, converted to SI at the boundary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Units {
    /// Accelerometer unit.
    pub accel: AccelUnit,
    /// Gyroscope unit.
    pub gyro: GyroUnit,
}

impl Default for Units {
    fn default() -> Self {
        Self {
            accel: AccelUnit::MetresPerSecondSquared,
            gyro: GyroUnit::RadiansPerSecond,
        }
    }
}

impl Units {
    fn accel_scale(&self) -> f64 {
        match self.accel {
            AccelUnit::MetresPerSecondSquared => 1.0,
            AccelUnit::StandardGravity => 9.80665,
        }
    }

    fn gyro_scale(&self) -> f64 {
        match self.gyro {
            GyroUnit::RadiansPerSecond => 1.0,
            GyroUnit::DegreesPerSecond => std::f64::consts::PI / 180.0,
        }
    }
}

/// What is wrong with an input, and where.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// The input could not be read at all.
    #[error("cannot read the input: {0}")]
    Io(#[from] std::io::Error),
    /// The input is empty: not even a header.
    #[error("the input is empty: expected a header line `t_s,ax,ay,az,gx,gy,gz[,mx,my,mz]`")]
    Empty,
    /// A required column is not in the header.
    #[error(
        "line 1: the header has no `{0}` column (expected `t_s,ax,ay,az,gx,gy,gz` and optionally `mx,my,mz`)"
    )]
    MissingColumn(&'static str),
    /// Only some of the magnetometer columns are present.
    #[error("line 1: the header has some but not all of `mx,my,mz`")]
    PartialMagnetometer,
    /// A column appears twice.
    #[error("line 1: the header names `{0}` twice")]
    DuplicateColumn(String),
    /// A row has the wrong number of fields.
    #[error("line {line}: expected {expected} fields, found {found}")]
    FieldCount {
        /// 1-based line number.
        line: u64,
        /// Fields in the header.
        expected: usize,
        /// Fields in this row.
        found: usize,
    },
    /// A field is not a number.
    #[error("line {line}: `{column}` is `{text}`, expected a number")]
    NotANumber {
        /// 1-based line number.
        line: u64,
        /// The column's name.
        column: &'static str,
        /// The offending text.
        text: String,
    },
    /// A field is NaN or infinite.
    #[error("line {line}: `{column}` is {text}, expected a finite number")]
    NotFinite {
        /// 1-based line number.
        line: u64,
        /// The column's name.
        column: &'static str,
        /// The offending text.
        text: String,
    },
    /// Time does not increase.
    #[error(
        "line {line}: time {t_s} s is not after the previous sample's {previous_s} s (time must increase)"
    )]
    TimeNotIncreasing {
        /// 1-based line number.
        line: u64,
        /// This row's time (s).
        t_s: f64,
        /// The previous row's time (s).
        previous_s: f64,
    },
    /// A line is longer than [`MAX_LINE_BYTES`]: not a row of samples (a stream without
    /// line ends, or the wrong device), and not held in memory.
    #[error(
        "line {line} is longer than {MAX_LINE_BYTES} bytes: not a CSV row of samples (is the source sending line ends?)"
    )]
    LineTooLong {
        /// 1-based line number.
        line: u64,
    },
    /// The CSV itself is malformed (for example an unterminated quote).
    #[error("line {line}: malformed CSV: {message}")]
    Malformed {
        /// 1-based line number.
        line: u64,
        /// What the CSV reader said.
        message: String,
    },
}

/// Longest line read (bytes). A row of samples is under 200; a longer line is refused as
/// it arrives, so that an input without line ends cannot fill the memory.
pub const MAX_LINE_BYTES: usize = 64 * 1024;

/// The reader under the CSV parser: counts the bytes since the last line end.
struct LineLimit<R> {
    inner: R,
    /// Bytes since the last `\n`.
    run: usize,
    /// Line ends seen.
    lines: u64,
}

/// The error [`LineLimit`] reads as, inside the CSV parser's I/O error.
#[derive(Debug, thiserror::Error)]
#[error("line {line} is longer than {MAX_LINE_BYTES} bytes")]
struct LineTooLong {
    line: u64,
}

impl<R: Read> Read for LineLimit<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        for (k, segment) in buf[..n].split(|&b| b == b'\n').enumerate() {
            if k > 0 {
                self.lines += 1;
                self.run = 0;
            }
            self.run += segment.len();
            if self.run > MAX_LINE_BYTES {
                let line = self.lines + 1;
                return Err(std::io::Error::new(
                    std::io::ErrorKind::InvalidData,
                    LineTooLong { line },
                ));
            }
        }
        Ok(n)
    }
}

const COLUMNS: [&str; 10] = ["t_s", "ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz"];

/// What a reader reads, for messages about the columns it does not.
const COLUMNS_READ: &str =
    "the columns read are t_s, ax, ay, az, gx, gy, gz and optionally mx, my, mz, in any case";

/// A streaming reader of samples from CSV.
pub struct SampleReader<R: Read> {
    csv: csv::Reader<LineLimit<R>>,
    record: csv::ByteRecord,
    /// Field index of each of `COLUMNS`; the magnetometer's are `None` when absent.
    index: [Option<usize>; 10],
    width: usize,
    units: Units,
    previous_t: Option<f64>,
    has_mag: bool,
    /// Header names that are none of `COLUMNS`.
    ignored: Vec<String>,
}

impl<R: Read> SampleReader<R> {
    /// Reads and checks the header.
    pub fn new(reader: R, units: Units) -> Result<Self, InputError> {
        let mut csv = csv::ReaderBuilder::new()
            .has_headers(true)
            .flexible(true)
            .trim(csv::Trim::All)
            .buffer_capacity(1 << 16)
            .from_reader(LineLimit {
                inner: reader,
                run: 0,
                lines: 0,
            });
        let header = csv.byte_headers().map_err(|e| csv_error(e, 1))?.clone();
        if header.is_empty() || (header.len() == 1 && header[0].is_empty()) {
            return Err(InputError::Empty);
        }
        let mut index = [None; 10];
        let mut ignored = vec![];
        for (i, name) in header.iter().enumerate() {
            let name = String::from_utf8_lossy(name);
            // `Mx` and `mx` are the same column; a column of neither is kept aside, and named
            match COLUMNS
                .iter()
                .position(|c| c.eq_ignore_ascii_case(name.trim()))
            {
                Some(k) if index[k].is_some() => {
                    return Err(InputError::DuplicateColumn(name.into_owned()));
                }
                Some(k) => index[k] = Some(i),
                None => ignored.push(name.trim().to_owned()),
            }
        }
        if let Some(k) = (0..7).find(|&k| index[k].is_none()) {
            return Err(InputError::MissingColumn(COLUMNS[k]));
        }
        let mag_count = index[7..].iter().filter(|i| i.is_some()).count();
        if mag_count != 0 && mag_count != 3 {
            return Err(InputError::PartialMagnetometer);
        }
        Ok(Self {
            csv,
            record: csv::ByteRecord::new(),
            index,
            width: header.len(),
            units,
            previous_t: None,
            has_mag: mag_count == 3,
            ignored,
        })
    }

    /// The header's columns that are not read (none of `t_s,ax,ay,az,gx,gy,gz,mx,my,mz`,
    /// in any case): a caller should say so, in case one was meant as a magnetometer's.
    pub fn ignored_columns(&self) -> &[String] {
        &self.ignored
    }

    /// What a caller says of the columns not read, if there are any.
    pub fn ignored_columns_warning(&self) -> Option<String> {
        (!self.ignored.is_empty()).then(|| {
            format!(
                "not reading the columns {}: {COLUMNS_READ}",
                self.ignored.join(", ")
            )
        })
    }

    /// Whether the input has magnetometer columns.
    pub fn has_magnetometer(&self) -> bool {
        self.has_mag
    }

    /// Bytes consumed so far (for progress).
    pub fn bytes_read(&self) -> u64 {
        self.csv.position().byte()
    }

    /// The next sample, `None` at the end of the input.
    pub fn next_sample(&mut self) -> Result<Option<Sample>, InputError> {
        let line = loop {
            let line = self.csv.position().line() + 1;
            if !self
                .csv
                .read_byte_record(&mut self.record)
                .map_err(|e| csv_error(e, line))?
            {
                return Ok(None);
            }
            let line = self.record.position().map_or(line, |p| p.line());
            if self.record.len() == self.width {
                break line;
            }
            // a blank line reads as one empty field, and is passed over
            if !(self.record.len() == 1 && self.record[0].is_empty()) {
                return Err(InputError::FieldCount {
                    line,
                    expected: self.width,
                    found: self.record.len(),
                });
            }
        };
        let mut v = [0.0f64; 10];
        // a device may leave the field out of some rows: all three blank is a sample
        // without one (one or two blank is an error, below)
        let field = self.has_mag
            && !self.index[7..]
                .iter()
                .all(|i| i.is_some_and(|i| self.record[i].is_empty()));
        let count = if field { 10 } else { 7 };
        for (k, slot) in v.iter_mut().enumerate().take(count) {
            let i = self.index[k].unwrap_or(0);
            *slot = parse_field(&self.record[i], line, COLUMNS[k])?;
        }
        let t = v[0];
        if let Some(previous_s) = self.previous_t
            && t <= previous_s
        {
            return Err(InputError::TimeNotIncreasing {
                line,
                t_s: t,
                previous_s,
            });
        }
        self.previous_t = Some(t);
        let a = Vector3::new(v[1], v[2], v[3]) * self.units.accel_scale();
        let g = Vector3::new(v[4], v[5], v[6]) * self.units.gyro_scale();
        let m = field.then(|| Vector3::new(v[7], v[8], v[9]));
        // every field was checked finite above, so this cannot fail; map it anyway
        Sample::new(t, a, g, m)
            .map(Some)
            .map_err(|e| InputError::NotFinite {
                line,
                column: "sample",
                text: e.to_string(),
            })
    }
}

impl<R: Read> Iterator for SampleReader<R> {
    type Item = Result<Sample, InputError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_sample().transpose()
    }
}

fn parse_field(bytes: &[u8], line: u64, column: &'static str) -> Result<f64, InputError> {
    let text = std::str::from_utf8(bytes).map_err(|_| InputError::NotANumber {
        line,
        column,
        text: quoted(&String::from_utf8_lossy(bytes)),
    })?;
    let value: f64 = text.parse().map_err(|_| InputError::NotANumber {
        line,
        column,
        text: quoted(text),
    })?;
    if value.is_finite() {
        Ok(value)
    } else {
        Err(InputError::NotFinite {
            line,
            column,
            text: text.to_owned(),
        })
    }
}

/// `text` for a message: at most 60 characters of it.
fn quoted(text: &str) -> String {
    match text.char_indices().nth(60) {
        Some((cut, _)) => format!("{}... ({} bytes)", &text[..cut], text.len()),
        None => text.to_owned(),
    }
}

fn csv_error(e: csv::Error, line: u64) -> InputError {
    let line = e.position().map_or(line, |p| p.line());
    match e.into_kind() {
        csv::ErrorKind::Io(io) => {
            match io.get_ref().and_then(|e| e.downcast_ref::<LineTooLong>()) {
                Some(too_long) => InputError::LineTooLong {
                    line: too_long.line,
                },
                None => InputError::Io(io),
            }
        }
        other => InputError::Malformed {
            line,
            message: format!("{other:?}"),
        },
    }
}

/// Reads a whole input into memory (for commands that need every sample at once).
pub fn read_all<R: Read>(reader: R, units: Units) -> Result<Vec<Sample>, InputError> {
    SampleReader::new(reader, units)?.collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<Sample>, InputError> {
        read_all(text.as_bytes(), Units::default())
    }

    const HEADER: &str = "t_s,ax,ay,az,gx,gy,gz\n";

    #[test]
    fn reads_samples_in_any_column_order_with_optional_magnetometer() {
        let v = parse("gx,gy,gz,t_s,ax,ay,az,mx,my,mz\n0.1,0.2,0.3,0.0,1,2,3,4,5,6\n").unwrap();
        assert_eq!(v.len(), 1);
        assert_eq!(v[0].t_s(), 0.0);
        assert_eq!(*v[0].accel(), Vector3::new(1.0, 2.0, 3.0));
        assert_eq!(*v[0].gyro(), Vector3::new(0.1, 0.2, 0.3));
        assert_eq!(v[0].mag(), Some(&Vector3::new(4.0, 5.0, 6.0)));
        let v = parse(&format!("{HEADER}0,0,0,9.8,0,0,0\n")).unwrap();
        assert_eq!(v[0].mag(), None);
    }

    #[test]
    fn column_names_are_read_in_any_case_and_the_others_are_named() {
        let text = "T_S,Ax,Ay,Az,Gx,Gy,Gz,Mx,My,Mz,roll, yaw\n0,1,2,3,4,5,6,7,8,9,10,11\n";
        let mut r = SampleReader::new(text.as_bytes(), Units::default()).unwrap();
        assert!(r.has_magnetometer());
        assert_eq!(r.ignored_columns(), ["roll", "yaw"]);
        let s = r.next_sample().unwrap().unwrap();
        assert_eq!(s.mag(), Some(&Vector3::new(7.0, 8.0, 9.0)));
        assert!(matches!(
            parse("t_s,ax,AX,ay,az,gx,gy,gz\n"),
            Err(InputError::DuplicateColumn(c)) if c == "AX"
        ));
    }

    #[test]
    fn a_row_without_its_field_is_a_sample_without_one() {
        let v =
            parse("t_s,ax,ay,az,gx,gy,gz,mx,my,mz\n0,0,0,9.8,0,0,0,1,2,3\n0.01,0,0,9.8,0,0,0,,,\n")
                .unwrap();
        assert_eq!(v[0].mag(), Some(&Vector3::new(1.0, 2.0, 3.0)));
        assert_eq!(v[1].mag(), None);
        // one blank of three is not a field left out: it is named
        let e = parse("t_s,ax,ay,az,gx,gy,gz,mx,my,mz\n0,0,0,9.8,0,0,0,1,,3\n").unwrap_err();
        assert!(e.to_string().contains("my"), "{e}");
    }

    #[test]
    fn converts_g_and_degrees_per_second_to_si() {
        let units = Units {
            accel: AccelUnit::StandardGravity,
            gyro: GyroUnit::DegreesPerSecond,
        };
        let v = read_all(format!("{HEADER}0,0,0,1,180,0,0\n").as_bytes(), units).unwrap();
        assert!((v[0].accel().z - 9.80665).abs() < 1e-12);
        assert!((v[0].gyro().x - std::f64::consts::PI).abs() < 1e-12);
    }

    #[test]
    fn a_missing_column_is_named() {
        let e = parse("t_s,ax,ay,az,gx,gz\n").unwrap_err();
        assert!(matches!(e, InputError::MissingColumn("gy")), "{e}");
        assert!(e.to_string().contains("line 1"));
    }

    #[test]
    fn text_in_a_number_field_names_line_and_column() {
        let e = parse(&format!("{HEADER}0,0,0,9.8,0,0,0\n0.01,0,abc,9.8,0,0,0\n")).unwrap_err();
        assert!(
            matches!(
                e,
                InputError::NotANumber {
                    line: 3,
                    column: "ay",
                    ..
                }
            ),
            "{e}"
        );
        assert_eq!(e.to_string(), "line 3: `ay` is `abc`, expected a number");
    }

    #[test]
    fn nan_and_infinity_are_refused() {
        let e = parse(&format!("{HEADER}0,0,0,NaN,0,0,0\n")).unwrap_err();
        assert!(
            matches!(
                e,
                InputError::NotFinite {
                    line: 2,
                    column: "az",
                    ..
                }
            ),
            "{e}"
        );
        let e = parse(&format!("{HEADER}0,0,0,9.8,inf,0,0\n")).unwrap_err();
        assert!(
            matches!(
                e,
                InputError::NotFinite {
                    line: 2,
                    column: "gx",
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn time_going_backwards_or_repeating_is_refused() {
        let e = parse(&format!("{HEADER}0.02,0,0,9.8,0,0,0\n0.01,0,0,9.8,0,0,0\n")).unwrap_err();
        assert!(
            matches!(e, InputError::TimeNotIncreasing { line: 3, .. }),
            "{e}"
        );
        let e = parse(&format!("{HEADER}0.02,0,0,9.8,0,0,0\n0.02,0,0,9.8,0,0,0\n")).unwrap_err();
        assert!(
            matches!(e, InputError::TimeNotIncreasing { line: 3, .. }),
            "{e}"
        );
    }

    #[test]
    fn a_short_row_is_refused_with_its_line() {
        let e = parse(&format!("{HEADER}0,0,0,9.8,0,0,0\n0.01,0,0,9.8\n")).unwrap_err();
        assert!(
            matches!(
                e,
                InputError::FieldCount {
                    line: 3,
                    expected: 7,
                    found: 4
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn an_empty_input_and_a_partial_magnetometer_are_refused() {
        assert!(matches!(parse(""), Err(InputError::Empty)));
        assert!(matches!(
            parse("t_s,ax,ay,az,gx,gy,gz,mx,my\n"),
            Err(InputError::PartialMagnetometer)
        ));
    }
}
