//! The run plan (`vicinity::run`, issue 31): a library caller gets what `vicinity compute` does.
//! Its shape follows the limits (whole, bricked in memory, bricked from the file); its output (a
//! file, or the light in memory) is the whole run's light volume bit for bit in every shape (the
//! CPU's bricked runs are exact, `tests/bricks.rs`); a shard's or a brick's sums are the
//! engine's; and it refuses what the command line refuses before writing anything.

mod common;

use std::path::Path;

use common::{random_volume, Rng};
use vicinity::run::{Input, Limits, Output, Part, Plan, Shape};
use vicinity::{io, Backend, Engine, Params, Radius, Volume};

fn params() -> Params {
    Params {
        directions: 42,
        radius: Radius::Voxels(6.0),
        backend: Backend::Cpu,
        ..Params::default()
    }
}

fn cpu() -> Engine {
    Engine::new(Backend::Cpu).unwrap()
}

/// The light values of a file the plan wrote.
fn light_of(path: &Path) -> Vec<f32> {
    match io::read(path).unwrap().into_samples() {
        vicinity::Samples::F32(values) => values,
        other => panic!("{}: a light volume is f32, not {other:?}", path.display()),
    }
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

fn plan<'a>(input: Input<'a>, limits: Limits, output: &Path) -> vicinity::Result<Plan<'a>> {
    let output = Output::Light {
        path: output.to_path_buf(),
        gzip: false,
    };
    Plan::new(input, &params(), Backend::Cpu, limits, output)
}

fn in_memory(volume: &Volume) -> Input<'static> {
    Input::Volume {
        volume: volume.clone(),
        name: "random".into(),
        sources: Vec::new(),
    }
}

#[test]
fn every_shape_writes_the_whole_runs_light_volume() {
    let mut rng = Rng(31);
    let volume = random_volume(&mut rng, 20, 4000);
    let want = cpu().compute(&volume, &params()).unwrap().values;
    let dir = tempfile::tempdir().unwrap();

    let whole = plan(
        in_memory(&volume),
        Limits::default(),
        &dir.path().join("whole.nrrd"),
    )
    .unwrap();
    assert_eq!(whole.shape(), Shape::Whole);
    let outcome = whole.run(&cpu(), &mut |_, _| {}).unwrap();
    assert!(
        outcome.stats.is_some(),
        "a whole run reports the engine's statistics"
    );
    assert_eq!(light_of(&dir.path().join("whole.nrrd")), want);

    let size = [4, 5, 3];
    let limits = Limits {
        brick: Some(size),
        memory_limit: None,
    };
    let bricked = plan(in_memory(&volume), limits, &dir.path().join("bricked.nrrd")).unwrap();
    let halo = vicinity::brick::halo(&params(), volume.spacing()).unwrap();
    let count = vicinity::grid::Brick::plan(volume.dims(), size, halo)
        .unwrap()
        .len();
    match bricked.shape() {
        Shape::Bricked {
            size: got,
            bricks,
            read_by_brick,
            ..
        } => {
            assert_eq!((got, bricks, read_by_brick), (size, count, false));
            assert!(count > 1, "the bricks cut the grid");
        }
        other => panic!("a brick size plans a bricked run, not {other:?}"),
    }
    bricked.run(&cpu(), &mut |_, _| {}).unwrap();
    assert_eq!(light_of(&dir.path().join("bricked.nrrd")), want);

    // To memory (a library caller's, Python's, the renderer's), whole and bricked, from a volume
    // owned by the plan or lent to it.
    for limits in [Limits::default(), limits] {
        let lent = Input::Borrowed {
            volume: &volume,
            name: "lent".into(),
            sources: Vec::new(),
        };
        for input in [in_memory(&volume), lent] {
            let plan = Plan::new(input, &params(), Backend::Cpu, limits, Output::Memory);
            let outcome = plan.unwrap().run(&cpu(), &mut |_, _| {}).unwrap();
            assert_eq!(outcome.light.unwrap().values, want, "{limits:?}");
        }
    }
    assert_eq!(files_in(dir.path()), ["bricked.nrrd", "whole.nrrd"]);
}

#[test]
fn a_raw_file_under_a_memory_limit_is_read_brick_by_brick() {
    let mut rng = Rng(7);
    let volume = random_volume(&mut rng, 24, 12000);
    let want = cpu().compute(&volume, &params()).unwrap().values;
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("input.nrrd");
    io::write(&input, &volume, false).unwrap();

    // The largest limit under which the whole run does not fit: the plan must brick.
    let whole_bytes = vicinity::memory_needed_on(&volume, &params(), Backend::Cpu);
    let limits = Limits {
        memory_limit: Some(whole_bytes),
        brick: None,
    };
    let output = dir.path().join("light.nrrd");
    let planned = plan(Input::file(&input), limits, &output).unwrap();
    let Shape::Bricked {
        read_by_brick,
        memory_estimate,
        bricks,
        ..
    } = planned.shape()
    else {
        panic!("a run over its limit is bricked")
    };
    assert!(read_by_brick, "a raw NRRD's bricks are read from the file");
    assert!(bricks > 1);
    assert!(memory_estimate <= whole_bytes, "the bricks fit the limit");
    planned.run(&cpu(), &mut |_, _| {}).unwrap();
    assert_eq!(light_of(&output), want);
}

#[test]
fn refusals_come_before_anything_is_written() {
    let mut rng = Rng(3);
    let volume = random_volume(&mut rng, 10, 500);
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("input.nrrd");
    io::write(&input, &volume, false).unwrap();
    let before = std::fs::read(&input).unwrap();

    // The output is the input: refused, the input unchanged, nothing else in the folder.
    let err = plan(Input::file(&input), Limits::default(), &input)
        .err()
        .unwrap();
    assert!(err.to_string().contains("input"), "{err}");
    // An unknown output name is refused before the input is read (it does not exist).
    let missing = dir.path().join("missing.nrrd");
    let err = plan(
        Input::file(&missing),
        Limits::default(),
        &dir.path().join("light.png"),
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("light.png"), "{err}");
    // A NaN sample is refused naming the file, in a bricked plan too.
    let mut values = vec![0.5f32; volume.len()];
    values[volume.len() / 2] = f32::NAN;
    let bad = Volume::new(
        volume.dims(),
        vicinity::Samples::F32(values),
        volume.geometry.clone(),
    )
    .unwrap();
    let nan = dir.path().join("nan.nrrd");
    io::write(&nan, &bad, false).unwrap();
    let limits = Limits {
        brick: Some([4, 4, 4]),
        memory_limit: None,
    };
    // Read whole (a volume in memory), the plan refuses it; read brick by brick from the file,
    // the brick holding it does, and the output is never published.
    let err = plan(in_memory(&bad), limits, &dir.path().join("light.nrrd"))
        .err()
        .unwrap();
    assert!(err.to_string().contains("NaN"), "{err}");
    let planned = plan(Input::file(&nan), limits, &dir.path().join("light.nrrd")).unwrap();
    assert!(matches!(
        planned.shape(),
        Shape::Bricked {
            read_by_brick: true,
            ..
        }
    ));
    let err = planned.run(&cpu(), &mut |_, _| {}).err().unwrap();
    assert!(
        err.to_string().contains("nan.nrrd") && err.to_string().contains("NaN"),
        "{err}"
    );
    assert_eq!(std::fs::read(&input).unwrap(), before);
    assert_eq!(files_in(dir.path()), ["input.nrrd", "nan.nrrd"]);
}

#[test]
fn sums_of_a_shard_and_of_a_part_are_the_engines() {
    let mut rng = Rng(11);
    let volume = random_volume(&mut rng, 18, 3000);
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("input.nrrd");
    io::write(&input, &volume, false).unwrap();
    let set = vicinity::DirectionSet::icosphere(params().directions).unwrap();
    let shard = set.shard(1, 3).unwrap();
    let options = || vicinity::RunOptions {
        directions: Some(&shard),
        ..Default::default()
    };
    let sums_plan = |part, name: &str| {
        let output = Output::Sums {
            path: dir.path().join(name),
            shard: [1, 3],
            part,
        };
        Plan::new(
            Input::file(&input),
            &params(),
            Backend::Cpu,
            Limits::default(),
            output,
        )
    };

    let whole = sums_plan(None, "whole.sums").unwrap();
    assert_eq!(whole.shape(), Shape::Whole);
    whole.run(&cpu(), &mut |_, _| {}).unwrap();
    let (want, _) = cpu()
        .run_sums(&volume, &params(), options(), &mut |_, _| {})
        .unwrap();
    assert_eq!(
        io::sums::read(&dir.path().join("whole.sums")).unwrap().sums,
        want
    );

    // Brick 2 of the plan that bricks of 8 × 7 × 6 cut the grid into, read from the file alone.
    let size = [8, 7, 6];
    let halo = vicinity::brick::halo(&params(), volume.spacing()).unwrap();
    let bricks = vicinity::grid::Brick::plan(volume.dims(), size, halo).unwrap();
    assert!(bricks.len() > 2, "{} bricks", bricks.len());
    let part = Part {
        index: 2,
        count: bricks.len(),
        size,
    };
    let planned = sums_plan(Some(part), "part.sums").unwrap();
    assert!(matches!(
        planned.shape(),
        Shape::Part { brick, read_by_brick: true, .. } if brick == bricks[2]
    ));
    planned.run(&cpu(), &mut |_, _| {}).unwrap();
    let grown = vicinity::brick::sub_volume(&volume, bricks[2].grown).unwrap();
    let placement = bricks[2].placement(volume.dims());
    let (want, _) = cpu()
        .run_brick_sums(&grown, &placement, &params(), options(), &mut |_, _| {})
        .unwrap();
    assert_eq!(
        io::sums::read(&dir.path().join("part.sums")).unwrap().sums,
        want
    );

    // A part count that is not the plan's is refused, naming the right one; nothing is written.
    let wrong = Part {
        count: bricks.len() + 1,
        ..part
    };
    let err = sums_plan(Some(wrong), "wrong.sums").err().unwrap();
    let expected = format!("cuts this grid into {} bricks", bricks.len());
    assert!(err.to_string().contains(&expected), "{err}");
    assert!(!dir.path().join("wrong.sums").exists());
}
