//! `vicinity bench`: the CPU sweep's walks side by side (`vicinity gpu-bench` is in
//! `gpu_bench.rs`).

use std::path::PathBuf;

use clap::Args;
use serde_json::json;
use vicinity::cpu::sweep::Walk;
use vicinity::{Params, Radius, Volume};

use crate::args::{parse_edge, Failure};

#[derive(Args)]
pub struct BenchArgs {
    /// Sweeps timed per measurement (spread over the sphere).
    #[arg(long, default_value_t = 8)]
    sweeps: usize,
    /// A real CT to include (skipped with a message when absent).
    #[arg(long, default_value = "../shared/data/cthead.nrrd")]
    cthead: PathBuf,
    /// Largest synthetic phantom edge (128 and this are timed).
    #[arg(long, default_value_t = 256, value_parser = parse_edge)]
    size: usize,
    /// CPU walks to time side by side (default: every one this CPU supports; the first listed
    /// is the baseline for the speed-up column, and the last is the walk whose independence of
    /// r and speed over the brute-force oracle are measured).
    #[arg(long, value_delimiter = ',')]
    walks: Vec<Walk>,
    /// Timed passes per figure; the least is reported (the one least disturbed by other load).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// Voxels sampled for the brute-force oracle's rate.
    #[arg(long, default_value_t = 2000)]
    oracle_voxels: usize,
    /// Also time each stage of every lockstep walk (copy-in, window and queue, table levels,
    /// keep pass and searches, terms) on each volume, in one more pass.
    #[arg(long)]
    stages: bool,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    json: bool,
}

fn params(r: f64) -> Params {
    Params {
        radius: Radius::Voxels(r),
        ..Params::default()
    }
}

pub fn bench(args: BenchArgs) -> Result<(), Failure> {
    use vicinity::bench::spread_pairs;
    use vicinity::field::Field;
    let pairs = spread_pairs(args.sweeps.max(1));
    let walks = if args.walks.is_empty() {
        Walk::supported()
    } else {
        args.walks.clone()
    };
    let best = Walk::best();
    // The walk whose r-independence and oracle speed-up are measured: the detected one by
    // default (the last of `Walk::supported`), any other when listed last.
    let measured = *walks
        .last()
        .expect("never empty: the default list holds the line walk");
    let mut volumes: Vec<(String, Volume)> = vec![
        ("phantom 128³".into(), vicinity::synthetic::phantom(128)),
        (
            format!("phantom {0}³", args.size),
            vicinity::synthetic::phantom(args.size),
        ),
    ];
    match vicinity::io::read(&args.cthead) {
        Ok(v) => volumes.insert(1, (args.cthead.display().to_string(), v)),
        Err(e) => note!("skipping cthead: {e}"),
    }
    let threads = rayon::current_num_threads();
    let cpu = cpu_model();
    let isa = vicinity::cpu::lockstep::Isa::detect();
    let available: Vec<String> = Walk::supported().iter().map(Walk::to_string).collect();
    if !args.json {
        out!(
            "CPU: {cpu}; instruction set detected: {} (lockstep walk {best}); walks available here: {}",
            isa.name(),
            available.join(", ")
        );
        out!(
            "CPU sweep, {threads} threads, r in voxel widths; ms per sweep (one direction pair), the least of {} passes, over {} directions spread over the 2562-sphere, the 3 axes and the 4 body diagonals; `stream` is one pass reading every voxel's rank and normal and updating its two sums ({threads} threads)",
            args.repeat.max(1),
            pairs.len()
        );
        out!("| volume | dims | walk | stream ms | spread r=100 | × stream | axes | diagonals | speed-up vs {} |", walks[0]);
        out!("|---|---|---|---|---|---|---|---|---|");
    }
    let mut rows = Vec::new();
    let mut radii = Vec::new();
    let mut timed_stages = Vec::new();
    for (name, volume) in &volumes {
        let field = Field::new(volume)?;
        rows.extend(walk_rows(&args, name, volume, &field, &walks, &pairs)?);
        radii.push(radius_row(&args, name, &field, measured, &pairs)?);
        if args.stages {
            timed_stages.extend(time_stages(name, &field, &walks, &pairs)?);
        }
    }
    let speedups = oracle_rows(&args, &volumes[0], measured, &pairs)?;
    let stages = if args.stages {
        stage_rows(&args, &timed_stages)?
    } else {
        Vec::new()
    };
    if args.json {
        out!(
            "{}",
            json!({"threads": threads, "cpu": cpu, "isa": isa.name(), "walks_available": available, "best_walk": best.to_string(), "measured_walk": measured.to_string(), "rows": rows, "radius": radii, "oracle": speedups, "stages": stages})
        );
    }
    Ok(())
}

/// Each walk's ms per sweep on one volume (spread directions, the axes, the diagonals), against
/// a streaming pass and the first walk.
fn walk_rows(
    args: &BenchArgs,
    name: &str,
    volume: &Volume,
    field: &vicinity::field::Field,
    walks: &[Walk],
    pairs: &[glam::DVec3],
) -> Result<Vec<serde_json::Value>, Failure> {
    use vicinity::bench::{axis_pairs, diagonal_pairs, seconds_per_sweep_with, streaming_seconds};
    let d = volume.dims();
    let stream = streaming_seconds(field, 5);
    let mut baseline = None;
    let mut rows = Vec::new();
    for &walk in walks {
        let time = |pairs: &[glam::DVec3]| {
            seconds_per_sweep_with(field, &params(100.0), pairs, walk, args.repeat)
        };
        let (spread, axes, diagonals) =
            (time(pairs)?, time(&axis_pairs())?, time(&diagonal_pairs())?);
        let speedup = baseline.get_or_insert(spread).to_owned() / spread;
        if !args.json {
            out!(
                "| {name} | {}×{}×{} | {walk} | {:.1} | {:.1} | {:.2} | {:.1} | {:.1} | {speedup:.2} |",
                d[0], d[1], d[2], stream * 1e3, spread * 1e3, spread / stream, axes * 1e3, diagonals * 1e3
            );
        }
        rows.push(json!({"volume": name, "dims": d, "walk": walk.to_string(),
            "stream_seconds": stream, "seconds_per_sweep_r100": spread, "of_stream": spread / stream,
            "axes_seconds": axes, "diagonals_seconds": diagonals, "speedup": speedup,
            "updates_per_second": 2.0 * volume.len() as f64 / spread}));
    }
    Ok(rows)
}

/// Independence of r, with one walk (the last listed): the two radii alternate, so that a
/// change in the machine's load falls on both.
fn radius_row(
    args: &BenchArgs,
    name: &str,
    field: &vicinity::field::Field,
    best: Walk,
    pairs: &[glam::DVec3],
) -> Result<serde_json::Value, Failure> {
    let once = |r: f64| vicinity::bench::seconds_per_sweep_with(field, &params(r), pairs, best, 1);
    let (mut t8, mut t200) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..args.repeat.max(1) {
        t8 = t8.min(once(8.0)?);
        t200 = t200.min(once(200.0)?);
    }
    if !args.json {
        note!(
            "{name}, {best}: r = 8: {:.1} ms, r = 200: {:.1} ms per sweep: r200/r8 = {:.2}",
            t8 * 1e3,
            t200 * 1e3,
            t200 / t8
        );
    }
    Ok(
        json!({"volume": name, "walk": best.to_string(), "seconds_r8": t8, "seconds_r200": t200, "ratio_r200_r8": t200 / t8}),
    )
}

/// Speed-up of a walk (the last listed) over the brute-force oracle, per voxel-direction.
fn oracle_rows(
    args: &BenchArgs,
    (name, volume): &(String, Volume),
    best: Walk,
    pairs: &[glam::DVec3],
) -> Result<Vec<serde_json::Value>, Failure> {
    use vicinity::bench::{oracle_seconds_per_update, seconds_per_sweep_with};
    let field = vicinity::field::Field::new(volume)?;
    let dirs = vicinity::DirectionSet::from_pairs(pairs)?;
    let mut speedups = Vec::new();
    for r in [32.0, 100.0] {
        let sweep = seconds_per_sweep_with(&field, &params(r), pairs, best, args.repeat)?
            / (2.0 * volume.len() as f64);
        let oracle =
            oracle_seconds_per_update(volume, &field, &params(r), &dirs, args.oracle_voxels)?;
        if !args.json {
            out!(
                "sweep ({best}) vs brute-force oracle on {name}, r = {r}: {:.2} ns vs {:.1} ns per voxel-direction: {:.0}× faster",
                sweep * 1e9,
                oracle * 1e9,
                oracle / sweep
            );
        }
        speedups.push(json!({"radius": r, "sweep_ns": sweep * 1e9, "oracle_ns": oracle * 1e9, "speedup": oracle / sweep}));
    }
    Ok(speedups)
}

/// One volume's stage times for each lockstep walk: (volume, walk, wall seconds, seconds per
/// stage), r = 100 over the spread directions.
type StageTimes = (String, Walk, f64, [f64; 5]);

/// Times the stages of every lockstep walk of `walks` on one volume's field.
fn time_stages(
    name: &str,
    field: &vicinity::field::Field,
    walks: &[Walk],
    pairs: &[glam::DVec3],
) -> Result<Vec<StageTimes>, Failure> {
    let mut times = Vec::new();
    for &walk in walks.iter().filter(|w| matches!(w, Walk::Lockstep(_))) {
        let (wall, stages) =
            vicinity::bench::stage_seconds_per_sweep(field, &params(100.0), pairs, walk)?;
        times.push((name.to_string(), walk, wall, stages));
    }
    Ok(times)
}

/// Where each lockstep walk's time goes on each volume: ms per sweep of each stage, summed over
/// the threads, beside the pass's wall time; printed as a table (unless `--json`) and returned
/// as JSON rows.
fn stage_rows(args: &BenchArgs, times: &[StageTimes]) -> Result<Vec<serde_json::Value>, Failure> {
    use vicinity::cpu::lockstep::stages::Stage;
    if !args.json {
        let names: Vec<&str> = Stage::ALL.iter().map(|s| s.name()).collect();
        out!("Lockstep stages, r = 100, ms per sweep summed over the threads (one pass over the spread directions, its wall time beside):");
        out!("| volume | walk | wall | {} | total |", names.join(" | "));
        out!("|---|---|---|{}---|", "---|".repeat(names.len()));
    }
    let mut rows = Vec::new();
    for (name, walk, wall, stages) in times {
        let total: f64 = stages.iter().sum();
        if !args.json {
            let cells: Vec<String> = stages.iter().map(|s| format!("{:.1}", s * 1e3)).collect();
            out!(
                "| {name} | {walk} | {:.1} | {} | {:.1} |",
                wall * 1e3,
                cells.join(" | "),
                total * 1e3
            );
        }
        let by_stage: serde_json::Map<String, serde_json::Value> = Stage::ALL
            .iter()
            .zip(stages)
            .map(|(s, t)| (s.name().to_string(), json!(t)))
            .collect();
        rows.push(json!({"volume": name, "walk": walk.to_string(), "wall_seconds": wall, "stage_seconds": by_stage}));
    }
    Ok(rows)
}

/// The processor's name as the OS gives it (Linux: /proc/cpuinfo's "model name", or on aarch64
/// its "CPU part"), for naming the machine a table was measured on.
fn cpu_model() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    ["model name", "Hardware", "CPU part"]
        .iter()
        .find_map(|key| {
            info.lines()
                .filter_map(|l| l.split_once(':'))
                .find(|(k, _)| k.trim() == *key)
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| format!("unknown {} processor", std::env::consts::ARCH))
}
