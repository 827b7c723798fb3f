//! What the accuracy tests share: where the recordings are (they are other people's, kept
//! beside the repository in `../shared`, never copied into it), and the plain baseline each
//! folder's README lists.

#![allow(dead_code, unreachable_pub)]

use std::collections::HashMap;
use std::path::PathBuf;

/// Whether `STRIDER_SKIP_REAL_DATA=1` says to skip the tests over `../shared` when it is
/// missing (a machine without the recordings); otherwise such a test fails.
pub fn skipping_real_data() -> bool {
    std::env::var("STRIDER_SKIP_REAL_DATA").is_ok_and(|v| v == "1")
}

/// The folder `../shared/NAME` (or `$STRIDER_DATA` / `$STRIDER_CORPUS`), which must exist:
/// a test over recordings that finds none fails, saying where they should be, unless
/// `STRIDER_SKIP_REAL_DATA=1`, when it is `None` and the test is said to be skipped on the
/// terminal (written to the process's stderr, which the test harness does not capture).
pub fn shared_dir(name: &str, env: &str) -> Option<PathBuf> {
    let dir = std::env::var_os(env).map(PathBuf::from).unwrap_or_else(|| {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../shared")
            .join(name)
    });
    if dir.join("README.md").is_file() {
        return Some(dir);
    }
    assert!(
        skipping_real_data(),
        "the recordings of ../shared/{name} are needed here: put the folder at {} (beside the \
         repository) or point ${env} at it (STRIDER_SKIP_REAL_DATA=1 skips these tests)",
        dir.display()
    );
    use std::io::Write;
    let _ = writeln!(
        std::io::stderr(),
        "SKIPPED: a test over ../shared/{name} ({} is missing; STRIDER_SKIP_REAL_DATA=1)",
        dir.display()
    );
    None
}

/// `../shared/data`.
pub fn data_dir() -> Option<PathBuf> {
    shared_dir("data", "STRIDER_DATA")
}

/// `../shared/corpus`.
pub fn corpus_dir() -> Option<PathBuf> {
    shared_dir("corpus", "STRIDER_CORPUS")
}

/// The plain baseline of a folder's README, per recording: (final error %, RMS error m),
/// either missing where the README has no figure; a baseline that "fails" scores infinity.
pub fn baselines(dir: &std::path::Path) -> HashMap<String, (Option<f64>, Option<f64>)> {
    let text = std::fs::read_to_string(dir.join("README.md")).expect("the README reads");
    let mut out = HashMap::new();
    let mut header: Option<Vec<String>> = None;
    for line in text.lines() {
        let cells: Vec<String> = line
            .trim()
            .trim_matches('|')
            .split('|')
            .map(|c| c.trim().to_owned())
            .collect();
        if cells.len() < 3 {
            header = None;
            continue;
        }
        if cells[0] == "recording" {
            header = Some(cells);
            continue;
        }
        let Some(h) = &header else { continue };
        let col = |names: &[&str]| h.iter().position(|c| names.contains(&c.as_str()));
        let (Some(fin), Some(rms)) = (
            col(&["baseline final %", "final error %"]),
            col(&["baseline RMS m", "RMS error m"]),
        ) else {
            continue;
        };
        let num = |s: &str| match s {
            "fails" => Some(f64::INFINITY),
            _ => s.parse::<f64>().ok(),
        };
        let (f, r) = (num(&cells[fin]), num(&cells[rms]));
        if f.is_some() || r.is_some() {
            out.insert(cells[0].clone(), (f, r));
        }
    }
    out
}
