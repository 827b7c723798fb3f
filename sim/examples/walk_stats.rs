//! Prints a simulated walk's key figures (length, stances, peak rates and forces) for every
//! built-in path and gait: `cargo run -p strider-sim --example walk_stats`.

use strider_sim::{BUILTIN_PATHS, ErrorPreset, Gait, SimConfig, WalkPath, simulate};

fn main() -> Result<(), strider_sim::SimError> {
    println!(
        "| path | gait | length (m) | strides | stances | duration (s) | peak rate (deg/s) | peak |f| (g) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for name in BUILTIN_PATHS {
        for gait in Gait::ALL {
            let path = WalkPath::builtin(name).expect("a built-in");
            let sim = simulate(&path, &SimConfig::new(gait.params(), ErrorPreset::None))?;
            let peak_rate = sim
                .samples
                .iter()
                .map(|s| s.gyro.norm())
                .fold(0.0, f64::max);
            let peak_f = sim
                .samples
                .iter()
                .map(|s| s.accel.norm())
                .fold(0.0, f64::max);
            println!(
                "| {name} | {gait} | {:.3} | {} | {} | {:.1} | {:.0} | {:.2} |",
                sim.path_length_m(),
                sim.stride_count(),
                sim.stances().len(),
                sim.duration_s(),
                peak_rate.to_degrees(),
                peak_f / 9.80665
            );
            if name == "calibration-turns" {
                break;
            }
        }
    }
    Ok(())
}
