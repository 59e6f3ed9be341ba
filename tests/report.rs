//! The report on small inputs (what CI runs): its numbers are sane — error against the closed
//! forms falls as directions rise where direction sampling dominates, every setting is run and
//! timed (no assertion on time: that would be a flaky test), the GPU agrees with the CPU within the f32 bound — and its files are what it says.

mod common;

use vicinity::report::{self, scenes, RealInput, ReportOptions, Row, Variant};
use vicinity::{Backend, Occlusion, Params};

fn backends() -> Vec<Backend> {
    #[cfg(feature = "gpu")]
    if common::gpu().is_some() {
        return vec![Backend::Cpu, Backend::Gpu];
    }
    vec![Backend::Cpu]
}

fn rows_of<'a>(rows: &'a [Row], scene: &str, backend: Backend) -> Vec<&'a Row> {
    rows.iter()
        .filter(|r| r.scene == scene && r.backend == backend && r.variant == Variant::Default)
        .collect()
}

/// Where direction sampling dominates (the well and the trench, whose openings 12 directions
/// barely resolve), the error at 642 directions is several times that at 12; the discrete
/// scenes keep a floor from voxelisation, so only the fall is asserted, not a rate.
#[test]
fn error_falls_and_time_rises_with_directions_on_the_analytic_scenes() {
    let options = ReportOptions {
        directions: vec![12, 42, 162, 642],
        backends: backends(),
        ring_depths: vec![2],
        ..ReportOptions::default()
    };
    let analytic = vec![scenes::well(), scenes::trench(), scenes::shell()];
    let rows = report::run(&analytic, &[], &options, &mut |_| {}).unwrap();
    for scene in ["well", "trench"] {
        let cpu = rows_of(&rows, scene, Backend::Cpu);
        assert_eq!(cpu.len(), 4);
        let (first, last) = (cpu[0], cpu[3]);
        eprintln!(
            "{scene}: rms {:.3e} at 12, {:.3e} at 642",
            first.rms, last.rms
        );
        assert!(last.rms < first.rms / 4.0, "{scene}: {first:?} {last:?}");
    }
    for r in &rows {
        assert!(r.rms.is_finite() && r.max <= 1.0 && r.p99 <= r.max && r.rms <= r.max);
    }
    // Every curve ran every direction count, in order, and timed each run. (Time itself is not
    // asserted: under load a 12-direction run on lavapipe once took longer than a 642 one.)
    for (key, curve) in report::curves(&rows) {
        let counts: Vec<usize> = curve.iter().map(|r| r.directions).collect();
        assert_eq!(counts, vec![12, 42, 162, 642], "{key}");
        assert!(
            curve
                .iter()
                .all(|r| r.seconds.is_finite() && r.seconds > 0.0),
            "{key}"
        );
    }
    // The GPU (f32 sums) equals the CPU (f64) within (2N + 7.5)·2⁻²⁴ at every probe, whatever
    // its ring depth; the ring is a speed option, never an accuracy one.
    for r in rows.iter().filter(|r| r.backend == Backend::Gpu) {
        let bound = (2.0 * r.directions as f64 + 7.5) * 2f64.powi(-24);
        assert!(r.vs_cpu.unwrap() <= bound, "{r:?}");
    }
}

/// The real CT head with the reference at 162 directions: the matrix stops below the reference
/// (642 is left out), and the error falls from 12 to 42 directions.
#[test]
fn real_volume_error_falls_towards_the_reference() {
    let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/data/headsq.nrrd")).unwrap();
    let volume = vicinity::io::nrrd::read_bytes(std::path::Path::new("headsq"), &bytes).unwrap();
    let surface = report::surface_voxels(&volume, 1150.0);
    assert!(surface.len() > 1000);
    let options = ReportOptions {
        directions: vec![12, 42, 162, 642],
        reference: 162,
        occlusions: vec![Occlusion::Partial],
        backends: vec![Backend::Cpu],
        ..ReportOptions::default()
    };
    let real = [RealInput {
        name: "headsq".into(),
        volume,
        iso: 1150.0,
        params: Params::default(),
    }];
    let rows = report::run(&[], &real, &options, &mut |_| {}).unwrap();
    let d: Vec<usize> = rows.iter().map(|r| r.directions).collect();
    assert_eq!(
        d,
        vec![12, 42],
        "counts at or past the reference are left out"
    );
    assert!(rows[1].rms < rows[0].rms && rows[1].max < rows[0].max);
    assert!(rows.iter().all(|r| r.voxels == surface.len()));
}

#[test]
fn the_markdown_and_csv_hold_every_row() {
    let options = ReportOptions {
        directions: vec![12, 42, 162],
        backends: vec![Backend::Cpu],
        ..ReportOptions::default()
    };
    let rows = report::run(&[scenes::well()], &[], &options, &mut |_| {}).unwrap();
    let csv = report::csv(&rows);
    assert_eq!(csv.lines().count(), 1 + rows.len());
    assert!(csv.starts_with("scene,reference,backend,occlusion,directions"));
    let md = report::markdown(&rows, "# title");
    // Each row, and each curve's summary: where the paper's 312 directions fall (between 162 and
    // 642: not measured here, so no value).
    assert_eq!(md.lines().filter(|l| l.starts_with("| well |")).count(), 3);
    assert!(md.contains("| well; cpu binary default | – |"));
    let plot = report::plot::draw(&rows);
    assert!(plot.width() > 0 && plot.height() > 0);
}
