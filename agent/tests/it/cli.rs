//! `strider-agent track` and `calibrate` as a user meets them: a real process, real files,
//! exit status 2 and a message naming the line for every kind of bad input; and `run`'s
//! typed flags, which need no server to be refused or to give up.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

fn agent() -> Command {
    Command::new(env!("CARGO_BIN_EXE_strider-agent"))
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("strider-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `track -` with `input` on standard input.
fn track_stdin(input: &str, args: &[&str]) -> Output {
    let mut child = agent()
        .arg("track")
        .arg("-")
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    child.wait_with_output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A recording that stands for 1 s, then swings its foot for 0.6 s and stands again, 3 s
/// in all.
fn one_step(hz: f64) -> String {
    one_step_with_bias(hz, [0.0; 3], 3.0)
}

/// The same, read by a gyro with a constant bias (rad/s), `seconds` long.
fn one_step_with_bias(hz: f64, bias: [f64; 3], seconds: f64) -> String {
    let mut s = String::from("t_s,ax,ay,az,gx,gy,gz\n");
    let n = (seconds * hz) as usize;
    for i in 0..n {
        let t = i as f64 / hz;
        let swing = (1.0..1.6).contains(&t);
        let gy = if swing {
            4.0 * ((t - 1.0) / 0.6 * std::f64::consts::TAU).sin()
        } else {
            0.0
        };
        let [bx, by, bz] = bias;
        s.push_str(&format!("{t:.6},0,0,9.8,{bx},{:.6},{bz}\n", gy + by));
    }
    s
}

fn assert_bad_input(o: &Output, needle: &str) {
    assert_eq!(o.status.code(), Some(2), "stderr: {}", stderr(o));
    let e = stderr(o);
    assert!(e.contains(needle), "expected `{needle}` in: {e}");
    assert!(!e.contains("panicked"), "{e}");
}

#[test]
fn a_missing_column_is_named_with_exit_status_2() {
    let o = track_stdin("t_s,ax,ay,az,gx,gz\n0,0,0,9.8,0,0\n", &[]);
    assert_bad_input(&o, "line 1: the header has no `gy` column");
}

#[test]
fn text_in_a_number_field_names_its_line() {
    let o = track_stdin(
        "t_s,ax,ay,az,gx,gy,gz\n0,0,0,9.8,0,0,0\n0.005,0,0,9.8,zero,0,0\n",
        &[],
    );
    assert_bad_input(&o, "line 3: `gx` is `zero`, expected a number");
}

#[test]
fn nan_is_refused_with_its_line() {
    let o = track_stdin(
        "t_s,ax,ay,az,gx,gy,gz\n0,0,0,9.8,0,0,0\n0.005,NaN,0,9.8,0,0,0\n",
        &[],
    );
    assert_bad_input(&o, "line 3: `ax` is NaN, expected a finite number");
}

#[test]
fn infinity_is_refused_with_its_line() {
    let o = track_stdin(
        "t_s,ax,ay,az,gx,gy,gz\n0,0,0,9.8,0,0,0\n0.005,0,0,9.8,0,0,-inf\n",
        &[],
    );
    assert_bad_input(&o, "line 3: `gz` is -inf, expected a finite number");
}

#[test]
fn time_going_backwards_is_refused_with_its_line() {
    let o = track_stdin(
        "t_s,ax,ay,az,gx,gy,gz\n0.01,0,0,9.8,0,0,0\n0.005,0,0,9.8,0,0,0\n",
        &[],
    );
    assert_bad_input(
        &o,
        "line 3: time 0.005 s is not after the previous sample's 0.01 s",
    );
}

#[test]
fn time_repeating_is_refused_with_its_line() {
    let o = track_stdin(
        "t_s,ax,ay,az,gx,gy,gz\n0.01,0,0,9.8,0,0,0\n0.01,0,0,9.8,0,0,0\n",
        &[],
    );
    assert_bad_input(&o, "line 3: time 0.01 s is not after");
}

#[test]
fn a_recording_that_never_stands_still_is_refused() {
    let mut s = String::from("t_s,ax,ay,az,gx,gy,gz\n");
    for i in 0..1000 {
        s.push_str(&format!("{},0,0,9.8,3,0,0\n", i as f64 * 0.005));
    }
    let o = track_stdin(&s, &[]);
    assert_bad_input(&o, "never stands still");
}

#[test]
fn an_accelerometer_in_g_read_as_m_s2_is_refused_with_the_unit_to_use() {
    let in_g = one_step(100.0).replace(",0,0,9.8,", ",0,0,1.0,");
    let o = track_stdin(&in_g, &[]);
    assert_bad_input(
        &o,
        "the standing start measured a specific force of 1.000 m/s^2, not gravity's 9.8",
    );
    assert!(
        stderr(&o).contains("it reads about 1 at rest, so it is in g; add --accel-unit g"),
        "{}",
        stderr(&o)
    );
    // read as g, the same file tracks
    let o = track_stdin(&in_g, &["--accel-unit", "g"]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn settings_out_of_range_are_refused_before_reading_not_a_crash() {
    for (args, needle) in [
        (
            &["--min-stance", "1e300"][..],
            "the setting `stance.min_stance_s` = 1e300 is out of range: it must be over 0 and at most 5 s",
        ),
        (&["--min-stance", "inf"], "`stance.min_stance_s` = inf"),
        (
            &["--declination", "NaN"],
            "--declination must be between -180 and 180 degrees",
        ),
        (
            &["--mag-gate", "NaN"],
            "--mag-gate must be 0 or more degrees",
        ),
        (&["--still-margin", "NaN"], "`still_margin_rad_s` = NaN"),
    ] {
        // refused before the input is read: nothing on standard input
        let o = track_stdin("", args);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(
            e.contains(needle) && !e.contains("panicked"),
            "{args:?}: {e}"
        );
    }
}

#[test]
fn columns_not_read_are_named_in_a_warning() {
    let text = one_step(100.0)
        .replacen("gz\n", "gz,mag_x\n", 1)
        .replace("\n", ",0\n")
        .replacen("mag_x,0\n", "mag_x\n", 1);
    let o = track_stdin(&text, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("warning: -: not reading the columns mag_x"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn times_in_milliseconds_are_refused_with_the_likely_cause() {
    let mut s = String::from("t_s,ax,ay,az,gx,gy,gz\n");
    for i in 0..500 {
        s.push_str(&format!("{},0,0,9.8,0,0,0\n", i * 10));
    }
    let o = track_stdin(&s, &[]);
    assert_bad_input(
        &o,
        "the samples are 10.000 s apart (the median), more than the 0.5 s gap limit, so none can be integrated: is t_s in milliseconds?",
    );
}

#[test]
fn a_gyro_in_degrees_read_as_radians_is_refused_with_the_flag_to_use() {
    let text = one_step(100.0);
    let in_degrees: String = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 0 {
                return format!("{l}\n");
            }
            let mut f: Vec<String> = l.split(',').map(str::to_owned).collect();
            for v in &mut f[4..7] {
                *v = (v.parse::<f64>().unwrap().to_degrees()).to_string();
            }
            format!("{}\n", f.join(","))
        })
        .collect();
    let o = track_stdin(&in_degrees, &[]);
    assert_bad_input(&o, "it is in degrees per second; add --gyro-unit deg/s");
    // with the flag, the same file tracks, and nothing is said of the unit
    let o = track_stdin(&in_degrees, &["--gyro-unit", "deg/s"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("--gyro-unit"), "{}", stderr(&o));
    let o = track_stdin(&text, &[]);
    assert!(!stderr(&o).contains("degrees per second"), "{}", stderr(&o));
}

#[test]
fn a_unit_flag_given_wrongly_is_named_and_never_suggested_again() {
    let dir = temp_dir("units");
    let walk = simulated(
        &dir,
        "walk",
        "[[segment]]\ntype = \"straight\"\nlength_m = 10.0\n",
        &[],
    );
    let track = |args: &[&str]| agent().arg("track").arg(&walk).args(args).output().unwrap();
    // an SI walk read as g, or its gyro as deg/s: the flag given is the cause
    let o = track(&["--accel-unit", "g"]);
    assert_bad_input(&o, "so it is in m/s^2 already; drop --accel-unit g");
    assert!(!stderr(&o).contains("add --accel-unit"), "{}", stderr(&o));
    let o = track(&["--gyro-unit", "deg/s"]);
    assert_bad_input(
        &o,
        "it is in radians per second already; drop --gyro-unit deg/s",
    );
    let o = track(&[]);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_recording_too_short_to_stand_is_refused() {
    let o = track_stdin(
        "t_s,ax,ay,az,gx,gy,gz\n0,0,0,9.8,0,0,0\n0.005,0,0,9.8,0,0,0\n",
        &[],
    );
    assert_bad_input(&o, "too short");
}

#[test]
fn standing_only_is_said_to_be_too_short_or_still_not_never_still() {
    let still = |seconds: f64| {
        let mut s = String::from("t_s,ax,ay,az,gx,gy,gz\n");
        for i in 0..(seconds * 200.0) as usize {
            s.push_str(&format!("{},0,0,9.8,0.001,0,0\n", i as f64 * 0.005));
        }
        s
    };
    let o = track_stdin(&still(2.0), &[]);
    assert_bad_input(
        &o,
        "the recording is too short to track: 400 samples over 2.0 s",
    );
    assert!(!stderr(&o).contains("never stands still"), "{}", stderr(&o));
    let o = track_stdin(&still(30.0), &[]);
    assert_bad_input(&o, "the recording stands still for all of its 30.0 s");
}

#[test]
fn an_empty_input_is_refused() {
    let o = track_stdin("", &[]);
    assert_bad_input(&o, "the input is empty");
}

#[test]
fn a_missing_file_is_an_error_but_not_bad_input() {
    let o = agent()
        .args(["track", "/nonexistent/walk.csv"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("cannot open /nonexistent/walk.csv"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn csv_output_starts_with_the_standing_start() {
    let o = track_stdin(&one_step(200.0), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8(o.stdout.clone()).unwrap();
    let lines: Vec<&str> = out.lines().collect();
    assert!(
        lines[0].starts_with("t_s,north_m,east_m,up_m"),
        "{}",
        lines[0]
    );
    assert!(
        lines[1].starts_with("0.000000,0.0000,0.0000,0.0000"),
        "{}",
        lines[1]
    );
    assert_eq!(lines.len(), 3, "{out}");
    assert!(stderr(&o).contains("1 strides"), "{}", stderr(&o));
}

#[test]
fn json_and_geojson_outputs_parse_and_say_their_frame() {
    for (format, key) in [("json", "strides"), ("geojson", "features")] {
        let o = track_stdin(&one_step(200.0), &["--format", format]);
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert!(v.get(key).is_some(), "{v}");
        let text = v.to_string();
        assert!(text.contains("local"), "{text}");
        assert!(
            text.contains("first stride"),
            "no magnetometer: north is the first stride: {text}"
        );
    }
}

#[test]
fn units_in_g_and_degrees_per_second_track_the_same() {
    let si = one_step(200.0);
    let mut other = String::from("t_s,ax,ay,az,gx,gy,gz\n");
    for line in si.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        other.push_str(&format!(
            "{},{},{},{},{},{},{}\n",
            v[0],
            v[1] / 9.80665,
            v[2] / 9.80665,
            v[3] / 9.80665,
            v[4].to_degrees(),
            v[5].to_degrees(),
            v[6].to_degrees()
        ));
    }
    let a = track_stdin(&si, &[]);
    let b = track_stdin(&other, &["--accel-unit", "g", "--gyro-unit", "deg/s"]);
    assert!(a.status.success() && b.status.success(), "{}", stderr(&b));
    assert_eq!(
        String::from_utf8_lossy(&a.stdout),
        String::from_utf8_lossy(&b.stdout)
    );
}

#[test]
fn output_goes_to_a_file_with_dash_o() {
    let dir = temp_dir("out");
    let input = dir.join("walk.csv");
    std::fs::write(&input, one_step(200.0)).unwrap();
    let output = dir.join("track.csv");
    let o = agent()
        .arg("track")
        .arg(&input)
        .arg("-o")
        .arg(&output)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        std::fs::read_to_string(&output)
            .unwrap()
            .starts_with("t_s,north_m,east_m,up_m")
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn calibrate_writes_a_file_that_track_reads() {
    let dir = temp_dir("cal");
    let input = dir.join("still.csv");
    // still with a gyro bias, the step, and still again: 7.4 s still in all
    let text = one_step_with_bias(200.0, [0.01, -0.02, 0.005], 8.0);
    std::fs::write(&input, &text).unwrap();
    let cal = dir.join("cal.json");
    // one still orientation and no magnetometer: the gyro bias alone can be fitted
    let o = agent()
        .arg("calibrate")
        .arg(&input)
        .arg("-o")
        .arg(&cal)
        .args(["--fit", "gyro"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cal).unwrap()).unwrap();
    let bias = v["gyro_bias_rad_s"].as_array().unwrap();
    assert!((bias[0].as_f64().unwrap() - 0.01).abs() < 1e-9, "{v}");
    assert!((bias[1].as_f64().unwrap() + 0.02).abs() < 1e-6, "{v}");
    let o = agent()
        .arg("track")
        .arg(&input)
        .arg("--calibration")
        .arg(&cal)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_broken_calibration_file_is_refused_clearly() {
    let dir = temp_dir("badcal");
    let input = dir.join("walk.csv");
    std::fs::write(&input, one_step(200.0)).unwrap();
    let cal = dir.join("cal.json");
    std::fs::write(&cal, "{\"gyro\": 1}").unwrap();
    let o = agent()
        .arg("track")
        .arg(&input)
        .arg("--calibration")
        .arg(&cal)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("is not a calibration file"),
        "{}",
        stderr(&o)
    );
    std::fs::remove_dir_all(dir).ok();
}

/// `run` of a simulated walk against `server`, with an outbox in `dir`.
fn run_against(server: &str, dir: &std::path::Path, extra: &[&str]) -> Output {
    agent()
        .args([
            "run",
            "--server",
            server,
            "--token",
            "t",
            "--responder",
            "ana",
        ])
        .args(["--source", "sim:square", "--speed", "max", "--no-status"])
        .arg("--outbox")
        .arg(dir)
        .args(extra)
        .env("RUST_LOG", "error")
        .output()
        .unwrap()
}

#[test]
fn a_server_that_is_not_an_http_url_is_refused_before_anything_starts() {
    let dir = temp_dir("ftp");
    for bad in ["ftp://127.0.0.1:8080", "127.0.0.1:8080"] {
        let o = run_against(bad, &dir, &[]);
        assert_eq!(o.status.code(), Some(2), "{bad}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("expected a URL such as http://127.0.0.1:8080"),
            "{bad}: {}",
            stderr(&o)
        );
    }
    // not even the outbox was opened
    assert!(std::fs::read_dir(&dir).unwrap().next().is_none());
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn plain_http_beyond_loopback_and_an_unreadable_ca_are_refused_before_anything_starts() {
    let dir = temp_dir("plain");
    // refused before any connection is tried: no traffic leaves this machine
    let o = run_against("http://192.0.2.1:8080", &dir, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("--allow-plain-http") && stderr(&o).contains("https://"),
        "{}",
        stderr(&o)
    );
    let missing = dir.join("nowhere").join("ca.pem");
    let o = run_against(
        "https://127.0.0.1:1",
        &dir,
        &["--ca-cert", missing.to_str().unwrap()],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("--ca-cert") && stderr(&o).contains("ca.pem"),
        "{}",
        stderr(&o)
    );
    let not_pem = dir.join("not.pem");
    std::fs::write(&not_pem, "hello").unwrap();
    let o = run_against(
        "https://127.0.0.1:1",
        &dir,
        &["--ca-cert", not_pem.to_str().unwrap()],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("not.pem"), "{}", stderr(&o));
    // nothing but the file written here: not even the outbox was opened
    let entries: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().collect();
    assert_eq!(entries.len(), 1, "{entries:?}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_duration_with_units_gives_up_on_an_unreachable_server_with_exit_status_4() {
    let dir = temp_dir("unreachable");
    // nothing listens on port 1: every connection is refused at once
    let o = run_against("http://127.0.0.1:1", &dir, &["--give-up-after", "500ms"]);
    assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("the server at http://127.0.0.1:1 was unreachable"),
        "{}",
        stderr(&o)
    );
    let o = run_against("http://127.0.0.1:1", &dir, &["--give-up-after", "a while"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("such as 30s"), "{}", stderr(&o));
    std::fs::remove_dir_all(dir).ok();
}

/// A simulated recording of `segments` (a path file's `[[segment]]` tables), written to
/// `dir/name.csv`; `extra` goes to `simulate`.
fn simulated(dir: &std::path::Path, name: &str, segments: &str, extra: &[&str]) -> PathBuf {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, format!("name = \"{name}\"\n{segments}")).unwrap();
    let csv = dir.join(format!("{name}.csv"));
    let o = agent()
        .arg("simulate")
        .arg("--path")
        .arg(&path)
        .arg("-o")
        .arg(&csv)
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    csv
}

const STANDING: &str = "[[segment]]\ntype = \"pause\"\nseconds = 30.0\n";

#[test]
fn calibrate_refuses_what_a_recording_cannot_determine_and_says_why() {
    let dir = temp_dir("cal-refused");
    let standing = simulated(&dir, "standing", STANDING, &[]);
    let one_axis = simulated(
        &dir,
        "one-axis",
        "[[segment]]\ntype = \"pause\"\nseconds = 10.0\n\
         [[segment]]\ntype = \"rotate\"\naxis = [0.0, 0.0, 1.0]\nangle_deg = 720.0\nseconds = 30.0\n",
        &[],
    );
    let no_mag = simulated(&dir, "no-mag", STANDING, &["--no-magnetometer"]);
    // 3 s: the header and 600 rows at 200 Hz
    let text = std::fs::read_to_string(&standing).unwrap();
    let short = dir.join("short.csv");
    let rows: Vec<&str> = text.lines().take(601).collect();
    std::fs::write(&short, rows.join("\n") + "\n").unwrap();
    let cases: [(&PathBuf, &[&str], &[&str]); 4] = [
        (
            &standing,
            &[],
            &[
                "accel, iron cannot be calibrated",
                "accel: 1 still period, and the bias needs four or more",
                "iron: the fitted field is 0.00",
            ],
        ),
        (
            &one_axis,
            &["--fit", "iron"],
            &["iron: the sensor was turned about one axis only"],
        ),
        (
            &short,
            &["--fit", "gyro"],
            &["gyro: the recording is only 3.0 s long; the gyro bias needs at least 5 s still"],
        ),
        (
            &no_mag,
            &["--fit", "iron"],
            &["iron: the recording has no magnetometer columns"],
        ),
    ];
    for (input, args, reasons) in cases {
        let out = dir.join("cal.json");
        let o = agent()
            .arg("calibrate")
            .arg(input)
            .arg("-o")
            .arg(&out)
            .args(args)
            .output()
            .unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{}: {err}", input.display());
        for reason in reasons {
            assert!(
                err.contains(reason),
                "{}: {reason:?} not in {err}",
                input.display()
            );
        }
        assert!(err.contains("docs/calibration.md"), "{err}");
        assert!(!out.exists(), "nothing written for {}", input.display());
    }
    // what the procedure records calibrates every part
    let turns = dir.join("turns.csv");
    let o = agent()
        .args(["simulate", "--path", "calibration-turns", "-o"])
        .arg(&turns)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.join("cal.json");
    let o = agent()
        .arg("calibrate")
        .arg(&turns)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    for part in ["gyro bias", "accelerometer bias", "soft iron fitted"] {
        assert!(err.contains(part), "{part:?} not in {err}");
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn track_says_when_a_calibration_does_not_fit_the_recording() {
    let dir = temp_dir("cal-misfit");
    let walk = simulated(
        &dir,
        "walk",
        "[[segment]]\ntype = \"straight\"\nlength_m = 20.0\n[[segment]]\ntype = \"turn\"\nangle_deg = 180.0\n[[segment]]\ntype = \"straight\"\nlength_m = 20.0\n",
        &[],
    );
    // what `calibrate` wrote, before it checked, from 3 s of standing: an iron fit to noise
    let standing = simulated(&dir, "standing", STANDING, &[]);
    let samples = strider_agent::input::read_all(
        std::fs::File::open(&standing).unwrap(),
        strider_agent::input::Units::default(),
    )
    .unwrap();
    let (hard, soft) = strider_tracker::calibration::fit_magnetometer(&samples[..600]).unwrap();
    let noise_fit = strider_tracker::Calibration {
        mag_hard_iron: hard,
        mag_soft_iron: soft,
        ..strider_tracker::Calibration::default()
    };
    let bad = dir.join("bad.json");
    std::fs::write(&bad, serde_json::to_string(&noise_fit).unwrap()).unwrap();
    let good = dir.join("good.json");
    std::fs::write(
        &good,
        serde_json::to_string(&strider_tracker::Calibration::default()).unwrap(),
    )
    .unwrap();
    let warns = |cal: &PathBuf| {
        let o = agent()
            .arg("track")
            .arg(&walk)
            .arg("--calibration")
            .arg(cal)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        stderr(&o).contains("does not fit this recording's magnetometer")
    };
    assert!(warns(&bad), "the noise fit is not flagged");
    assert!(!warns(&good), "a calibration that fits is flagged");
    std::fs::remove_dir_all(dir).ok();
}

/// A sensor that is not there when the agent starts, a UDP address that cannot be bound and
/// a malformed one: each is bad input (exit 2) naming what is wrong, before any upload.
#[test]
fn a_missing_sensor_or_a_bad_listen_address_is_bad_input() {
    let dir = temp_dir("sensor");
    for (source, needle) in [
        (
            "mip:/dev/strider-no-such-sensor",
            "/dev/strider-no-such-sensor",
        ),
        (
            "osc-serial:/dev/strider-no-such-sensor",
            "/dev/strider-no-such-sensor",
        ),
        (
            "osc-udp:192.0.2.1:8001",
            "cannot listen on UDP 192.0.2.1:8001",
        ),
        ("osc-udp:8001", "osc-udp:0.0.0.0:8001"),
    ] {
        let o = agent()
            .args(["run", "--server", "http://127.0.0.1:9", "--token", "t"])
            .args(["--responder", "ana", "--no-status", "--source", source])
            .arg("--outbox")
            .arg(dir.join("outbox"))
            .output()
            .expect("run the agent");
        assert_bad_input(&o, needle);
    }
}
