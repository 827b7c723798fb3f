//! `track --plot` and `eval --plots`: SVG and PNG files are written, non-empty, with the
//! right headers, with and without the truth.

use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_strider-agent");

fn agent(args: &[&str], dir: &Path) {
    let out = Command::new(BIN)
        .args(args)
        .current_dir(dir)
        .output()
        .expect("run strider-agent");
    assert!(
        out.status.success(),
        "strider-agent {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn is_svg(path: &Path) -> bool {
    std::fs::read_to_string(path)
        .is_ok_and(|s| s.starts_with("<svg") && s.trim_end().ends_with("</svg>"))
}

fn is_png(path: &Path) -> bool {
    std::fs::read(path).is_ok_and(|b| b.len() > 100 && b.starts_with(b"\x89PNG\r\n\x1a\n"))
}

#[test]
fn track_and_eval_draw_svg_and_png() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    agent(
        &["simulate", "--path", "square", "--output", "square.csv"],
        d,
    );
    agent(
        &["track", "square.csv", "-o", "t.csv", "--plot", "plain.svg"],
        d,
    );
    agent(
        &[
            "track",
            "square.csv",
            "-o",
            "t.csv",
            "--plot",
            "truth.svg",
            "--truth",
            "square_truth.csv",
        ],
        d,
    );
    agent(
        &[
            "track",
            "square.csv",
            "-o",
            "t.csv",
            "--plot",
            "truth.png",
            "--truth",
            "square_truth.csv",
        ],
        d,
    );
    assert!(is_svg(&d.join("plain.svg")));
    assert!(is_svg(&d.join("truth.svg")));
    assert!(is_png(&d.join("truth.png")));
    let with = std::fs::read_to_string(d.join("truth.svg")).unwrap_or_default();
    let without = std::fs::read_to_string(d.join("plain.svg")).unwrap_or_default();
    assert!(
        with.contains("\ntruth\n") && !without.contains("\ntruth\n"),
        "the truth's legend only with --truth"
    );
    for text in [
        "square.csv: 44 strides",
        "final error",
        "% of the path",
        "RMS",
        "east (m)",
        "north (m)",
        "time (s)",
        "up (m)",
        "\nestimate\n",
        "\nstart\n",
        "\nend\n",
    ] {
        assert!(with.contains(text), "{text:?} is not in the SVG");
    }
    // the PNG has the same text: its title strip and its axis labels are drawn
    let dark = |file: &str, rows: std::ops::Range<u32>, cols: std::ops::Range<u32>| {
        let decoder = png::Decoder::new(std::fs::File::open(d.join(file)).expect("the PNG"));
        let mut reader = decoder.read_info().expect("a PNG");
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).expect("a frame");
        let channels = info.line_size / info.width as usize;
        let mut n = 0;
        for y in rows {
            for x in cols.clone() {
                let at = y as usize * info.line_size + x as usize * channels;
                if buf[at..at + 3].iter().all(|&c| c < 128) {
                    n += 1;
                }
            }
        }
        n
    };
    let title = dark("truth.png", 0..30, 0..1200);
    let east = dark("truth.png", 560..600, 200..400);
    assert!(
        title > 300 && east > 50,
        "title {title}, axis label {east} dark pixels"
    );

    agent(&["eval", ".", "--plots", "plots"], d);
    assert!(is_svg(&d.join("plots/square.svg")));
    agent(&["eval", ".", "--plots", "png", "--plot-format", "png"], d);
    assert!(is_png(&d.join("png/square.png")));
}

#[test]
fn an_unknown_plot_format_is_an_error() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    agent(
        &["simulate", "--path", "square", "--output", "square.csv"],
        d,
    );
    let out = Command::new(BIN)
        .args(["track", "square.csv", "-o", "t.csv", "--plot", "x.gif"])
        .current_dir(d)
        .output()
        .expect("run");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains(".svg or .png"));
}
