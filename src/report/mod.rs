//! Error against run time (`vicinity report`): a matrix of settings — direction counts, both
//! occlusion methods, every backend, the GPU's ring depth — each timed and compared with a
//! reference.
//!
//! - Analytic scenes ([`scenes`]): the reference is the continuum Ẽ in closed form at each probe.
//!   The error then holds both direction sampling and voxelisation; it falls with more directions
//!   until voxelisation dominates.
//! - Real volumes: the reference is the CPU result at [`ReportOptions::reference`] directions (same
//!   occlusion and radius). The error is then direction sampling alone.
//!
//! Errors are over a scene's probes: for real volumes the **surface voxels** of the isovalue V,
//! the corners of every cell whose corner values span V (exactly the voxels a trilinear
//! isosurface at V is interpolated from, [`crate::subset`]). Each row gives the RMS, the 99th
//! percentile (nearest rank: the ⌈0.99·n⌉-th smallest) and the maximum of |ΔẼ|, and the run's
//! wall time (normals, ranks, sweeps, ratio; no file I/O). Runs on real volumes compute only the
//! surface voxels (`Needed::Values`), which is exact there, so time is what a view of V costs.

pub mod plot;
pub mod scenes;

use crate::directions::DirectionSet;
use crate::engine::{Engine, RunOptions};
use crate::error::Result;
use crate::params::{Backend, Occlusion, Params};
use crate::subset::{Needed, Subset};
use crate::volume::Volume;

/// The settings the matrix walks.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportOptions {
    /// Direction counts (icosphere sizes).
    pub directions: Vec<usize>,
    /// Directions of the CPU reference for real volumes (counts at or above it are left out of
    /// their matrix).
    pub reference: usize,
    /// Occlusion methods for real volumes (analytic scenes use those their closed form holds for).
    pub occlusions: Vec<Occlusion>,
    /// `Backend::Cpu` and/or `Backend::Gpu`, each run on the process's shared engine
    /// ([`Engine::shared`]).
    pub backends: Vec<Backend>,
    /// GPU ring depths to time besides the default (None): smaller rings overflow more walks
    /// into the exact global-memory fallback.
    pub ring_depths: Vec<u32>,
    /// Direction counts the GPU runs, when fewer than `directions` (an emulated GPU such as
    /// lavapipe is slow, and its times say nothing about a real one).
    pub gpu_directions: Option<Vec<usize>>,
}

impl Default for ReportOptions {
    fn default() -> Self {
        ReportOptions {
            directions: vec![12, 42, 162, 642, 2562, 10242],
            reference: 10242,
            occlusions: vec![Occlusion::Partial, Occlusion::Binary],
            backends: vec![Backend::Cpu],
            ring_depths: Vec::new(),
            gpu_directions: None,
        }
    }
}

/// A real volume and the isovalue whose surface voxels are measured.
#[derive(Debug, Clone)]
pub struct RealInput {
    pub name: String,
    pub volume: Volume,
    pub iso: f64,
    /// Radius, heuristic (occlusion, backend and needed are set per run).
    pub params: Params,
}

/// What a row's errors are measured against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reference {
    /// The closed form (written "continuum").
    Continuum,
    /// The CPU at this many directions (written "cpu N").
    Cpu(usize),
}

impl std::fmt::Display for Reference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Reference::Continuum => f.pad("continuum"),
            Reference::Cpu(n) => f.pad(&format!("cpu {n}")),
        }
    }
}

impl std::str::FromStr for Reference {
    type Err = ();
    fn from_str(s: &str) -> std::result::Result<Reference, ()> {
        match s.strip_prefix("cpu ") {
            _ if s == "continuum" => Ok(Reference::Continuum),
            Some(n) => n.parse().map(Reference::Cpu).map_err(|_| ()),
            None => Err(()),
        }
    }
}

/// How a row's run differs from the default one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// Written "default".
    Default,
    /// A forced GPU ring depth (written "ring D").
    Ring(u32),
}

impl std::fmt::Display for Variant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Variant::Default => f.pad("default"),
            Variant::Ring(d) => f.pad(&format!("ring {d}")),
        }
    }
}

impl std::str::FromStr for Variant {
    type Err = ();
    fn from_str(s: &str) -> std::result::Result<Variant, ()> {
        match s.strip_prefix("ring ") {
            _ if s == "default" => Ok(Variant::Default),
            Some(d) => d.parse().map(Variant::Ring).map_err(|_| ()),
            None => Err(()),
        }
    }
}

/// One measured setting.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub scene: String,
    pub reference: Reference,
    /// `Cpu` or `Gpu`.
    pub backend: Backend,
    pub occlusion: Occlusion,
    pub directions: usize,
    pub variant: Variant,
    pub seconds: f64,
    /// Probes (surface voxels) the errors are over.
    pub voxels: usize,
    pub rms: f64,
    pub p99: f64,
    pub max: f64,
    /// GPU rows: max |Ẽ_gpu − Ẽ_cpu| over the probes at the same setting (f32 against f64 sums).
    pub vs_cpu: Option<f64>,
}

/// RMS, 99th percentile (nearest rank) and maximum of |got − want| over the probes.
pub fn errors(values: &[f32], probes: &[(usize, f64)]) -> (f64, f64, f64) {
    let mut d: Vec<f64> = probes
        .iter()
        .map(|&(i, want)| (values[i] as f64 - want).abs())
        .collect();
    if d.is_empty() {
        return (0.0, 0.0, 0.0);
    }
    d.sort_by(f64::total_cmp);
    let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
    let rank = ((0.99 * d.len() as f64).ceil() as usize).clamp(1, d.len());
    (rms, d[rank - 1], d[d.len() - 1])
}

/// The surface voxels of `iso`: every corner of a cell whose corner values span it.
pub fn surface_voxels(volume: &Volume, iso: f64) -> Vec<usize> {
    let subset = Subset::new(volume, &[[iso, iso]]);
    (0..volume.len()).filter(|&i| subset.needed[i]).collect()
}

/// One case the matrix runs: a volume, its parameters, probes, and what they are compared with.
struct Case<'a> {
    scene: String,
    volume: &'a Volume,
    params: Params,
    probes: Vec<(usize, f64)>,
    reference: Reference,
    /// Direction counts to run.
    directions: Vec<usize>,
}

/// Every scene and real volume with each occlusion method, its probes and reference values.
fn cases<'a>(
    analytic: &'a [scenes::Analytic],
    real: &'a [RealInput],
    options: &ReportOptions,
) -> Result<Vec<Case<'a>>> {
    let mut cases = Vec::new();
    for scene in analytic {
        for &occlusion in &scene.occlusions {
            cases.push(Case {
                scene: scene.name.to_string(),
                volume: &scene.volume,
                params: Params {
                    occlusion,
                    ..scene.params.clone()
                },
                probes: scene.probes.clone(),
                reference: Reference::Continuum,
                directions: options.directions.clone(),
            });
        }
    }
    for input in real {
        let surface = surface_voxels(&input.volume, input.iso);
        for &occlusion in &options.occlusions {
            let params = Params {
                occlusion,
                backend: Backend::Cpu,
                needed: Needed::Values(vec![[input.iso, input.iso]]),
                ..input.params.clone()
            };
            let dirs = DirectionSet::icosphere(options.reference)?;
            let run = RunOptions {
                directions: Some(&dirs),
                ..Default::default()
            };
            let (light, _) = Engine::cpu().run(&input.volume, &params, run, &mut |_, _| {})?;
            cases.push(Case {
                scene: format!("{} (iso {})", input.name, input.iso),
                volume: &input.volume,
                params,
                probes: surface
                    .iter()
                    .map(|&i| (i, light.values[i] as f64))
                    .collect(),
                reference: Reference::Cpu(options.reference),
                directions: options
                    .directions
                    .iter()
                    .copied()
                    .filter(|&n| n < options.reference)
                    .collect(),
            });
        }
    }
    Ok(cases)
}

/// Runs every case on every backend and setting, calling `progress` with each row.
pub fn run(
    analytic: &[scenes::Analytic],
    real: &[RealInput],
    options: &ReportOptions,
    progress: &mut dyn FnMut(&Row),
) -> Result<Vec<Row>> {
    let cases = cases(analytic, real, options)?;
    let mut rows = Vec::new();
    for case in &cases {
        for &n in &case.directions {
            let dirs = DirectionSet::icosphere(n)?;
            let mut cpu_values: Option<Vec<f32>> = None;
            for &backend in &options.backends {
                let skip = backend == Backend::Gpu
                    && options
                        .gpu_directions
                        .as_ref()
                        .is_some_and(|d| !d.contains(&n));
                if skip {
                    continue;
                }
                let mut variants = vec![Variant::Default];
                if backend == Backend::Gpu {
                    variants.extend(options.ring_depths.iter().map(|&d| Variant::Ring(d)));
                }
                let engine = Engine::shared(backend)?;
                for variant in variants {
                    let run = RunOptions {
                        directions: Some(&dirs),
                        ring_depth: match variant {
                            Variant::Ring(d) => Some(d),
                            Variant::Default => None,
                        },
                        cancel: None,
                    };
                    let (light, stats) =
                        engine.run(case.volume, &case.params, run, &mut |_, _| {})?;
                    let (rms, p99, max) = errors(&light.values, &case.probes);
                    let probe_values: Vec<f32> =
                        case.probes.iter().map(|&(i, _)| light.values[i]).collect();
                    let vs_cpu = match (&cpu_values, stats.backend) {
                        (Some(cpu), Backend::Gpu) => Some(
                            cpu.iter()
                                .zip(&probe_values)
                                .map(|(a, b)| (*a as f64 - *b as f64).abs())
                                .fold(0.0, f64::max),
                        ),
                        _ => None,
                    };
                    if stats.backend == Backend::Cpu {
                        cpu_values = Some(probe_values);
                    }
                    let row = Row {
                        scene: case.scene.clone(),
                        reference: case.reference,
                        backend: stats.backend,
                        occlusion: case.params.occlusion,
                        directions: n,
                        variant,
                        seconds: stats.seconds,
                        voxels: case.probes.len(),
                        rms,
                        p99,
                        max,
                        vs_cpu,
                    };
                    progress(&row);
                    rows.push(row);
                }
            }
        }
    }
    Ok(rows)
}

/// The rows as CSV, one header line.
pub fn csv(rows: &[Row]) -> String {
    let mut out = String::from(
        "scene,reference,backend,occlusion,directions,variant,seconds,voxels,rms,p99,max,vs_cpu\n",
    );
    for r in rows {
        out += &format!(
            "\"{}\",{},{},{},{},{},{:.6},{},{:.6e},{:.6e},{:.6e},{}\n",
            r.scene,
            r.reference,
            r.backend,
            r.occlusion.name(),
            r.directions,
            r.variant,
            r.seconds,
            r.voxels,
            r.rms,
            r.p99,
            r.max,
            r.vs_cpu.map_or(String::new(), |v| format!("{v:.3e}"))
        );
    }
    out
}

/// Reads rows back from [`csv`]'s output (to redraw a plot or a table without rerunning).
pub fn parse_csv(text: &str) -> std::result::Result<Vec<Row>, String> {
    let mut rows = Vec::new();
    for (n, line) in text.lines().enumerate().skip(1) {
        let bad = |what: &str| format!("line {}: {what}", n + 1);
        // The scene is quoted and may hold commas; the other fields do not.
        let rest = line
            .strip_prefix('"')
            .and_then(|l| l.split_once("\","))
            .ok_or_else(|| bad("expected a quoted scene name"))?;
        let f: Vec<&str> = rest.1.split(',').collect();
        if f.len() != 11 {
            return Err(bad("expected 12 fields"));
        }
        let num = |i: usize| f[i].parse::<f64>().map_err(|_| bad("expected a number"));
        rows.push(Row {
            scene: rest.0.to_string(),
            reference: f[0]
                .parse()
                .map_err(|_| bad("reference must be continuum or cpu N"))?,
            backend: match f[1] {
                "cpu" => Backend::Cpu,
                "gpu" => Backend::Gpu,
                _ => return Err(bad("backend must be cpu or gpu")),
            },
            occlusion: f[2]
                .parse()
                .map_err(|_| bad("occlusion must be partial or binary"))?,
            directions: num(3)? as usize,
            variant: f[4]
                .parse()
                .map_err(|_| bad("variant must be default or ring D"))?,
            seconds: num(5)?,
            voxels: num(6)? as usize,
            rms: num(7)?,
            p99: num(8)?,
            max: num(9)?,
            vs_cpu: if f[10].is_empty() {
                None
            } else {
                Some(num(10)?)
            },
        });
    }
    Ok(rows)
}

/// A curve: rows of one scene, backend, occlusion and variant, by direction count.
pub fn curves(rows: &[Row]) -> Vec<(String, Vec<&Row>)> {
    let mut out: Vec<(String, Vec<&Row>)> = Vec::new();
    for r in rows {
        let key = format!(
            "{}; {} {} {}",
            r.scene,
            r.backend,
            r.occlusion.name(),
            r.variant
        );
        match out.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(r),
            None => out.push((key, vec![r])),
        }
    }
    for (_, v) in &mut out {
        v.sort_by_key(|r| r.directions);
    }
    out
}

/// Least-squares slope of log y against log x.
pub fn log_slope(points: &[(f64, f64)]) -> Option<f64> {
    let p: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0)
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    if p.len() < 2 {
        return None;
    }
    let n = p.len() as f64;
    let (mx, my) = (
        p.iter().map(|q| q.0).sum::<f64>() / n,
        p.iter().map(|q| q.1).sum::<f64>() / n,
    );
    let sxx: f64 = p.iter().map(|q| (q.0 - mx).powi(2)).sum();
    let sxy: f64 = p.iter().map(|q| (q.0 - mx) * (q.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// y at x by linear interpolation of log y against log x between the neighbouring points.
pub fn log_interpolate(points: &[(f64, f64)], x: f64) -> Option<f64> {
    let w = points.windows(2).find(|w| w[0].0 <= x && x <= w[1].0)?;
    let ((x0, y0), (x1, y1)) = (w[0], w[1]);
    if y0 <= 0.0 || y1 <= 0.0 {
        return None;
    }
    let t = (x.ln() - x0.ln()) / (x1.ln() - x0.ln());
    Some((y0.ln() + t * (y1.ln() - y0.ln())).exp())
}

/// The rows as a Markdown table, then one line per curve: how time and error scale with the
/// direction count, and where the paper's 312 and 1272 directions fall.
pub fn markdown(rows: &[Row], header: &str) -> String {
    let mut out = format!("{header}\n\n| scene | backend | occlusion | variant | directions | seconds | surface voxels | RMS | p99 | max | max vs CPU |\n|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in rows {
        out += &format!(
            "| {} | {} | {} | {} | {} | {:.3} | {} | {:.2e} | {:.2e} | {:.2e} | {} |\n",
            r.scene,
            r.backend,
            r.occlusion.name(),
            r.variant,
            r.directions,
            r.seconds,
            r.voxels,
            r.rms,
            r.p99,
            r.max,
            r.vs_cpu.map_or("".into(), |v| format!("{v:.1e}"))
        );
    }
    out += "\n| curve | time ∝ N^a (N ≥ 162) | RMS ∝ N^b | RMS at 312 (paper) | RMS at 1272 (paper) | s at 312 | s at 1272 |\n|---|---:|---:|---:|---:|---:|---:|\n";
    for (key, c) in curves(rows) {
        let time: Vec<(f64, f64)> = c.iter().map(|r| (r.directions as f64, r.seconds)).collect();
        let err: Vec<(f64, f64)> = c.iter().map(|r| (r.directions as f64, r.rms)).collect();
        let late: Vec<(f64, f64)> = time.iter().copied().filter(|p| p.0 >= 162.0).collect();
        let f = |v: Option<f64>, digits: usize| v.map_or("–".into(), |x| format!("{x:.digits$}"));
        let e = |v: Option<f64>| v.map_or("–".into(), |x| format!("{x:.2e}"));
        out += &format!(
            "| {key} | {} | {} | {} | {} | {} | {} |\n",
            f(log_slope(&late), 2),
            f(log_slope(&err), 2),
            e(log_interpolate(&err, 312.0)),
            e(log_interpolate(&err, 1272.0)),
            f(log_interpolate(&time, 312.0), 3),
            f(log_interpolate(&time, 1272.0), 3),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_statistics_follow_their_definitions() {
        // |Δ| = 0, 1, …, 199 (scaled): RMS by the sum of squares, p99 the 198th smallest.
        let values: Vec<f32> = (0..200).map(|i| i as f32 / 256.0).collect();
        let probes: Vec<(usize, f64)> = (0..200).map(|i| (i, 0.0)).collect();
        let (rms, p99, max) = errors(&values, &probes);
        let want = ((0..200).map(|i| (i * i) as f64).sum::<f64>() / 200.0).sqrt() / 256.0;
        assert!((rms - want).abs() < 1e-12);
        assert_eq!(p99, 197.0 / 256.0);
        assert_eq!(max, 199.0 / 256.0);
        assert_eq!(errors(&[0.5], &[(0, 0.25)]), (0.25, 0.25, 0.25));
    }

    #[test]
    fn csv_round_trips() {
        let row = Row {
            scene: "cthead.nrrd (iso 1500), a, b".into(),
            reference: Reference::Cpu(10242),
            backend: Backend::Gpu,
            occlusion: Occlusion::Binary,
            directions: 642,
            variant: Variant::Ring(4),
            seconds: 1.5,
            voxels: 10,
            rms: 0.25,
            p99: 0.5,
            max: 0.75,
            vs_cpu: Some(1e-7),
        };
        let back = parse_csv(&csv(std::slice::from_ref(&row))).unwrap();
        assert_eq!(back, vec![row]);
        assert!(parse_csv("h\nno quote,1").unwrap_err().contains("line 2"));
    }

    #[test]
    fn slopes_and_interpolation_are_exact_on_power_laws() {
        let p: Vec<(f64, f64)> = [12.0, 42.0, 162.0, 642.0]
            .iter()
            .map(|&n: &f64| (n, 3.0 * n.powf(-0.5)))
            .collect();
        assert!((log_slope(&p).unwrap() + 0.5).abs() < 1e-12);
        let y = log_interpolate(&p, 312.0).unwrap();
        assert!((y - 3.0 * 312f64.powf(-0.5)).abs() < 1e-12);
        assert_eq!(log_interpolate(&p, 5000.0), None);
    }
}
