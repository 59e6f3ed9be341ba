//! The run plan (`vicinity::run`, issue 31): a library caller gets what `vicinity compute` does.
//! Its shape follows the limits (whole, bricked in memory, bricked from the file); its output (a
//! file, or the light in memory) is the whole run's light volume bit for bit in every shape (the
//! CPU's bricked runs are exact, `tests/bricks.rs`); a shard's or a brick's sums are the
//! engine's; and it refuses what the command line refuses before writing anything.

mod common;

use std::path::{Path, PathBuf};

use common::{random_volume, Rng};
use vicinity::run::{Input, Limits, Merge, Output, Part, Plan, Shape};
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

/// The sums of every shard (of the whole grid, or of every brick), written by sums plans.
fn write_sums(input: &Path, dir: &Path, size: Option<[usize; 3]>, shards: usize) -> Vec<PathBuf> {
    let whole = io::read(input).unwrap();
    let halo = vicinity::brick::halo(&params(), whole.spacing()).unwrap();
    let bricks = size.map_or(1, |s| {
        vicinity::grid::Brick::plan(whole.dims(), s, halo)
            .unwrap()
            .len()
    });
    let mut files = Vec::new();
    for index in 0..bricks {
        for shard in 0..shards {
            let path = dir.join(format!("{index}-{shard}.sums"));
            let output = Output::Sums {
                path: path.clone(),
                shard: [shard, shards],
                part: size.map(|size| Part {
                    index,
                    count: bricks,
                    size,
                }),
            };
            let plan = Plan::new(
                Input::file(input),
                &params(),
                Backend::Cpu,
                Limits::default(),
                output,
            )
            .unwrap();
            plan.run(&cpu(), &mut |_, _| {}).unwrap();
            files.push(path);
        }
    }
    // Any order.
    files.reverse();
    files
}

#[test]
fn a_merge_gives_the_whole_runs_light_in_memory_and_in_a_file() {
    let mut rng = Rng(5);
    let volume = random_volume(&mut rng, 16, 3000);
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("input.nrrd");
    io::write(&input, &volume, false).unwrap();
    let want = cpu().compute(&volume, &params()).unwrap().values;
    let parts = tempfile::tempdir().unwrap();
    let shards = tempfile::tempdir().unwrap();

    // A bricked run's parts (two shards of each brick): the whole run's light bit for bit.
    let size = volume.dims().map(|n| n.div_ceil(2));
    let files = write_sums(&input, parts.path(), Some(size), 2);
    let merge = Merge::new(files.clone(), Output::Memory).unwrap();
    assert!(merge.is_bricked() && merge.files() == files.len());
    assert_eq!(merge.dims(), volume.dims());
    let light = merge.run().unwrap().light.unwrap();
    assert_eq!(light.values, want);
    assert_eq!(light.geometry, volume.geometry);
    let path = dir.path().join("parts.nrrd");
    let file = Output::Light {
        path: path.clone(),
        gzip: false,
    };
    Merge::new(files, file).unwrap().run().unwrap();
    assert_eq!(light_of(&path), want);

    // Whole-grid shards: the sums added in shard order, in memory as in the file.
    let files = write_sums(&input, shards.path(), None, 3);
    let merge = Merge::new(files.clone(), Output::Memory).unwrap();
    assert!(!merge.is_bricked());
    let light = merge.run().unwrap().light.unwrap();
    for (a, b) in light.values.iter().zip(&want) {
        assert!((a - b).abs() <= 1e-6, "merged {a} vs whole {b}");
    }
    let path = dir.path().join("shards.nii");
    let file = Output::Light {
        path: path.clone(),
        gzip: false,
    };
    Merge::new(files.clone(), file).unwrap().run().unwrap();
    assert_eq!(light_of(&path), light.values);

    // Refused before anything is written: a missing shard, an output that is one of the sums.
    let err = Merge::new(files[1..].to_vec(), Output::Memory)
        .err()
        .unwrap();
    assert!(err.to_string().contains("missing: 2"), "{err}");
    let onto = Output::Light {
        path: files[0].clone(),
        gzip: false,
    };
    assert!(Merge::new(files.clone(), onto).is_err());
    assert_eq!(files_in(shards.path()).len(), 3);
}

#[test]
fn a_cancelled_run_stops_at_the_next_sweep_and_publishes_nothing() {
    let volume = vicinity::synthetic::phantom(12);
    let dir = tempfile::tempdir().unwrap();
    let mut engines = vec![("cpu", cpu())];
    if let Ok(gpu) = Engine::new(Backend::Gpu) {
        engines.push(("gpu", gpu));
    }
    for (name, engine) in &engines {
        let whole = Limits::default();
        let bricked = Limits {
            memory_limit: None,
            brick: Some([6, 12, 12]),
        };
        // The CPU hears of every sweep; the GPU of its submissions as the device finishes them
        // (all of one brick's may be heard at once), and stops before its next submission.
        let cases: &[Limits] = match *name {
            "cpu" => &[whole, bricked],
            _ => &[bricked],
        };
        for &limits in cases {
            let cancel = vicinity::Cancel::new();
            let path = dir.path().join("light.nrrd");
            let planned = plan(in_memory(&volume), limits, &path)
                .unwrap()
                .with_cancel(cancel.clone());
            assert!(planned.bricks() == 1 || planned.bricks() == 2);
            let mut heard = Vec::new();
            // Cancelled as the first sweeps are heard of: nothing after them runs.
            let result = planned.run(engine, &mut |done, total| {
                heard.push((done, total));
                cancel.cancel();
            });
            let what = format!("{name} {limits:?}: {heard:?}");
            assert!(matches!(result, Err(vicinity::Error::Cancelled)), "{what}");
            match *name {
                "cpu" => assert_eq!(heard.len(), 1, "{what}"),
                _ => assert!(!heard.is_empty(), "{what}"),
            }
            let (done, total) = heard[heard.len() - 1];
            assert!(done < total, "{what}");
            assert!(files_in(dir.path()).is_empty(), "{what}");
        }
        // Set before the run: it does not start.
        let cancel = vicinity::Cancel::new();
        cancel.cancel();
        let planned = plan(in_memory(&volume), whole, &dir.path().join("light.nrrd"))
            .unwrap()
            .with_cancel(cancel);
        let mut heard = 0;
        let err = planned.run(engine, &mut |_, _| heard += 1).err().unwrap();
        assert!(
            matches!(err, vicinity::Error::Cancelled) && heard == 0,
            "{name}"
        );
        assert!(files_in(dir.path()).is_empty(), "{name}");
    }
    // A merge cancelled before it runs writes nothing.
    let cancel = vicinity::Cancel::new();
    cancel.cancel();
    let input = dir.path().join("input.nrrd");
    io::write(&input, &volume, false).unwrap();
    let sums = tempfile::tempdir().unwrap();
    let files = write_sums(&input, sums.path(), None, 2);
    let out = dir.path().join("merged.nrrd");
    let merge = Merge::new(
        files,
        Output::Light {
            path: out,
            gzip: false,
        },
    )
    .unwrap()
    .with_cancel(cancel);
    assert!(matches!(merge.run(), Err(vicinity::Error::Cancelled)));
    assert_eq!(files_in(dir.path()), ["input.nrrd"]);
}

#[test]
fn a_placed_brick_and_a_shard_in_memory_are_the_whole_runs() {
    let mut rng = Rng(17);
    let volume = random_volume(&mut rng, 18, 4000);
    let want = cpu().compute(&volume, &params()).unwrap();
    let dims = volume.dims();
    // A chunk as Dask cuts it: the middle third of each axis, grown by the library's halo.
    let core = dims.map(|n| [n / 3, (2 * n / 3).max(n / 3)]);
    let halo = vicinity::brick::halo(&params(), volume.spacing()).unwrap();
    let brick = vicinity::grid::Brick::around(core, dims, halo);
    let grown = vicinity::grid::sub_volume(&volume, brick.grown).unwrap();
    let input = Input::Placed {
        volume: grown,
        placement: brick.placement(dims),
        name: "chunk".into(),
    };
    let placed = Plan::new(
        input,
        &params(),
        Backend::Cpu,
        Limits::default(),
        Output::Memory,
    )
    .unwrap();
    assert_eq!(placed.shape(), Shape::Placed(brick.placement(dims)));
    let light = placed.run(&cpu(), &mut |_, _| {}).unwrap().light.unwrap();
    assert_eq!(
        light.values,
        vicinity::grid::copy_box(&want.values, dims, core)
    );
    let first = core.map(|[lo, _]| lo);
    assert_eq!(
        light.geometry,
        vicinity::grid::shifted(&volume.geometry, first)
    );

    // One shard's sums, kept in memory: the engine's.
    let set = vicinity::DirectionSet::icosphere(params().directions).unwrap();
    let shard = set.shard(2, 3).unwrap();
    let options = vicinity::RunOptions {
        directions: Some(&shard),
        ..Default::default()
    };
    let (sums, _) = cpu()
        .run_sums(&volume, &params(), options, &mut |_, _| {})
        .unwrap();
    let output = Output::MemorySums {
        shard: [2, 3],
        part: None,
    };
    let plan = Plan::new(
        in_memory(&volume),
        &params(),
        Backend::Cpu,
        Limits::default(),
        output,
    )
    .unwrap();
    assert_eq!(
        plan.run(&cpu(), &mut |_, _| {}).unwrap().sums.unwrap(),
        sums
    );

    // A placed brick runs whole and gives light, not sums.
    let placed = |output| {
        let input = Input::Placed {
            volume: volume.clone(),
            placement: vicinity::grid::Placement::whole(dims),
            name: "chunk".into(),
        };
        Plan::new(input, &params(), Backend::Cpu, Limits::default(), output)
    };
    let sums_out = Output::MemorySums {
        shard: [0, 1],
        part: None,
    };
    assert!(placed(sums_out).is_err());
    assert!(placed(Output::Memory).is_ok());
}

#[cfg(feature = "gpu")]
#[test]
fn a_light_volume_left_on_the_device_is_the_engines() {
    use vicinity::gpu::LightFormat;
    let volume = vicinity::synthetic::phantom(14);
    let device = Output::Device {
        format: LightFormat::R32Float,
    };
    let planned = |limits, output| {
        let params = Params {
            backend: Backend::Gpu,
            ..params()
        };
        Plan::new(in_memory(&volume), &params, Backend::Gpu, limits, output)
    };
    // Computed whole, or not at all.
    let bricked = Limits {
        memory_limit: None,
        brick: Some([7, 14, 14]),
    };
    let err = planned(bricked, device.clone()).err().unwrap();
    assert!(err.to_string().contains("whole"), "{err}");
    // A CPU engine has no device to leave it on.
    let err = planned(Limits::default(), device.clone())
        .unwrap()
        .run(&cpu(), &mut |_, _| {})
        .err()
        .unwrap();
    assert!(
        matches!(err, vicinity::Error::BackendUnavailable(_)),
        "{err}"
    );
    let Ok(gpu) = Engine::new(Backend::Gpu) else {
        eprintln!("no GPU adapter (not even lavapipe): the device output is untested here");
        return;
    };
    let mut heard = 0;
    let outcome = planned(Limits::default(), device)
        .unwrap()
        .run(&gpu, &mut |_, _| heard += 1)
        .unwrap();
    assert!(heard > 0 && outcome.light.is_none());
    let on_device = outcome.device.unwrap();
    assert_eq!(on_device.texture.size().depth_or_array_layers, 14);
    let values = vicinity::gpu::read_light(gpu.gpu().unwrap(), &on_device.light).unwrap();
    let params = Params {
        backend: Backend::Gpu,
        ..params()
    };
    assert_eq!(values, gpu.compute(&volume, &params).unwrap().values);
}
