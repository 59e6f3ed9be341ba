//! `vicinity._native`: the Rust half of the Python package. It takes flat, C-contiguous sample
//! arrays (x fastest) with their sizes; `vicinity/__init__.py` turns numpy arrays of any dtype
//! and memory order into those and back. Every call releases the GIL while it computes.

use numpy::{PyArray1, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::{PyMemoryError, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use vicinity::brick::Placement;
use vicinity::run::{Input, Limits, Output, Plan};
use vicinity::{
    Backend, Cancel, Engine, Error, Geometry, Needed, Occlusion, Params, Radius, Samples,
    StepHeuristic, Volume,
};

/// A library error as the Python exception a caller expects, with the same message.
/// How a Python caller names each setting an error can name.
fn python_name(setting: vicinity::Setting) -> &'static str {
    use vicinity::Setting;
    match setting {
        Setting::Frame => "read(frame=)",
        Setting::Series => "read(series=)",
        Setting::Directions => "directions=",
        Setting::RawLayout => "a raw layout",
        Setting::Part => "the brick",
        Setting::Brick => "brick=",
        _ => "a setting",
    }
}

fn py_error(e: Error) -> PyErr {
    let message = e.naming(python_name);
    match e {
        Error::OutOfMemory { .. } => PyMemoryError::new_err(message),
        Error::Io { .. } => PyOSError::new_err(message),
        Error::Gpu(_) | Error::BackendUnavailable(_) => PyRuntimeError::new_err(message),
        _ => PyValueError::new_err(message),
    }
}

/// Runs `f`, turning a panic (a bug in vicinity) into an error instead of a `PanicException`,
/// which `except Exception` does not catch.
fn unpanicked<T>(f: impl FnOnce() -> vicinity::Result<T>) -> Result<vicinity::Result<T>, String> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(|panic| {
        panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a panic".into())
    })
}

/// The Python result of an [`unpanicked`] call: a panic is a `RuntimeError` naming it.
fn settle<T>(result: Result<vicinity::Result<T>, String>) -> PyResult<T> {
    match result {
        Ok(r) => r.map_err(py_error),
        Err(panic) => Err(PyRuntimeError::new_err(format!(
            "internal error in vicinity (please report it): {panic}"
        ))),
    }
}

/// The samples of a 1-D contiguous array of one of the eight sample types.
fn samples(array: &Bound<'_, PyUntypedArray>) -> PyResult<Samples> {
    macro_rules! take {
        ($($t:ty => $v:ident),*) => {
            $(
                if let Ok(a) = array.cast::<PyArray1<$t>>() {
                    return Ok(Samples::$v(a.readonly().as_slice()?.to_vec()));
                }
            )*
        };
    }
    take!(u8 => U8, i8 => I8, u16 => U16, i16 => I16, u32 => U32, i32 => I32, f32 => F32, f64 => F64);
    Err(PyValueError::new_err(format!(
        "unsupported sample type {}: use uint8, int8, uint16, int16, uint32, int32, float32 or float64",
        array.dtype()
    )))
}

fn volume(
    array: &Bound<'_, PyUntypedArray>,
    dims: [usize; 3],
    spacing: [f64; 3],
) -> PyResult<Volume> {
    let geometry = Geometry {
        spacing,
        ..Geometry::default()
    };
    Volume::new(dims, samples(array)?, geometry).map_err(py_error)
}

/// The run's parameters from the keyword options of `vicinity.compute`.
fn params(options: &Bound<'_, PyDict>) -> PyResult<Params> {
    fn get<'py, T: FromPyObjectOwned<'py>>(
        o: &Bound<'py, PyDict>,
        key: &str,
    ) -> PyResult<Option<T>> {
        match o.get_item(key)? {
            Some(v) if !v.is_none() => Ok(Some(v.extract().map_err(Into::into)?)),
            _ => Ok(None),
        }
    }
    let radius = match (
        get::<f64>(options, "radius")?,
        get::<f64>(options, "radius_mm")?,
    ) {
        (_, Some(mm)) => Radius::Physical(mm),
        (Some(r), None) => Radius::Voxels(r),
        (None, None) => Radius::default(),
    };
    let occlusion = match get::<String>(options, "occlusion")?.as_deref() {
        None => Occlusion::default(),
        Some(name) => name.parse().map_err(py_error)?,
    };
    let backend = match get::<String>(options, "backend")?.as_deref() {
        None => Backend::Auto,
        Some(name) => name.parse().map_err(py_error)?,
    };
    let needed = match get::<Vec<f64>>(options, "iso")? {
        Some(isos) => Needed::of_views(&[], &isos, &[]),
        None => Needed::All,
    };
    Ok(Params {
        directions: get(options, "directions")?.unwrap_or(642),
        radius,
        occlusion,
        step_heuristic: get::<bool>(options, "step_heuristic")?
            .unwrap_or(true)
            .then(StepHeuristic::default),
        backend,
        needed,
    })
}

/// Ẽ of every voxel (x fastest) of the volume `samples` (x fastest) of `dims` (x, y, z),
/// calling `progress(done, total)` (a Python callable, or None) after each sweep.
#[pyfunction]
fn compute<'py>(
    py: Python<'py>,
    samples: &Bound<'py, PyUntypedArray>,
    dims: [usize; 3],
    spacing: [f64; 3],
    options: &Bound<'py, PyDict>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyArray1<f32>>> {
    let volume = volume(samples, dims, spacing)?;
    let params = params(options)?;
    // An interrupt (Ctrl-C, Jupyter's stop button), or an exception the progress callback
    // raises, cancels the run at its next sweep and is raised as it came.
    let cancel = Cancel::new();
    let mut raised = None;
    let values = py.detach(|| {
        unpanicked(|| -> vicinity::Result<Vec<f32>> {
            // The library's run plan, as `vicinity compute` runs it, with the light kept in memory.
            let input = Input::Volume {
                volume,
                name: "array".into(),
                sources: Vec::new(),
            };
            let limits = Limits::default();
            let plan = Plan::new(input, &params, params.backend, limits, Output::Memory)?
                .with_cancel(cancel.clone());
            let engine = Engine::shared(params.backend)?;
            let outcome = plan.run(engine, &mut |done, total| {
                let heard = Python::attach(|py| {
                    py.check_signals()?;
                    match &progress {
                        Some(callback) => callback.call1(py, (done, total)).map(drop),
                        None => Ok(()),
                    }
                });
                if let Err(e) = heard {
                    raised.get_or_insert(e);
                    cancel.cancel();
                }
            })?;
            Ok(outcome
                .light
                .expect("a run to memory returns its light")
                .values)
        })
    });
    match (values, raised) {
        (Ok(Err(Error::Cancelled)), Some(e)) => Err(e),
        (values, _) => Ok(PyArray1::from_vec(py, settle(values)?)),
    }
}

/// Opens the process's engine for `backend` (once; later calls find it open): the backend it
/// computes on ("cpu" or "gpu") and what opening it had to say (`auto` without a GPU falls back
/// to the CPU, and says so).
#[pyfunction]
fn engine(py: Python<'_>, backend: &str) -> PyResult<(&'static str, Vec<String>)> {
    let choice: Backend = backend.parse().map_err(py_error)?;
    let engine = py.detach(|| Engine::shared(choice)).map_err(py_error)?;
    let used = match engine.backend() {
        Backend::Gpu => "gpu",
        _ => "cpu",
    };
    Ok((used, engine.warnings().to_vec()))
}

/// The values of a brick's core (x fastest): `samples` is the brick grown by its halo, at
/// `offset` in a grid of `whole`; `core` the inclusive ranges, in the brick's own indices, of
/// the voxels wanted.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn compute_brick<'py>(
    py: Python<'py>,
    samples: &Bound<'py, PyUntypedArray>,
    dims: [usize; 3],
    spacing: [f64; 3],
    offset: [usize; 3],
    whole: [usize; 3],
    core: [[usize; 2]; 3],
    options: &Bound<'py, PyDict>,
) -> PyResult<Bound<'py, PyArray1<f32>>> {
    let volume = volume(samples, dims, spacing)?;
    let params = params(options)?;
    let placement = Placement {
        offset,
        whole,
        core,
    };
    let values = py.detach(|| {
        unpanicked(|| -> vicinity::Result<Vec<f32>> {
            // The run plan of a brick Dask cut: its core's light.
            let input = Input::Placed {
                volume,
                placement,
                name: "block".into(),
            };
            let limits = Limits::default();
            let plan = Plan::new(input, &params, params.backend, limits, Output::Memory)?;
            let outcome = plan.run(Engine::shared(params.backend)?, &mut |_, _| {})?;
            Ok(outcome
                .light
                .expect("a placed run returns its light")
                .values)
        })
    });
    Ok(PyArray1::from_vec(py, settle(values)?))
}

/// The two sums per voxel (Σ L·c, Σ L_max·c; flat, 2 per voxel) of direction shard `index` of
/// `count`.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn shard_sums<'py>(
    py: Python<'py>,
    samples: &Bound<'py, PyUntypedArray>,
    dims: [usize; 3],
    spacing: [f64; 3],
    index: usize,
    count: usize,
    options: &Bound<'py, PyDict>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let volume = volume(samples, dims, spacing)?;
    let params = params(options)?;
    let sums = py.detach(|| {
        unpanicked(|| -> vicinity::Result<Vec<f64>> {
            // The run plan of one direction shard, its sums kept in memory.
            let input = Input::Volume {
                volume,
                name: "array".into(),
                sources: Vec::new(),
            };
            let output = Output::MemorySums {
                shard: [index, count],
                part: None,
            };
            let plan = Plan::new(input, &params, params.backend, Limits::default(), output)?;
            let outcome = plan.run(Engine::shared(params.backend)?, &mut |_, _| {})?;
            let sums = outcome.sums.expect("a sums run to memory returns its sums");
            Ok(sums.into_iter().flatten().collect())
        })
    });
    Ok(PyArray1::from_vec(py, settle(sums)?))
}

/// Ẽ from summed shards (flat, 2 per voxel).
#[pyfunction]
fn finish<'py>(
    py: Python<'py>,
    sums: &Bound<'py, PyArray1<f64>>,
) -> PyResult<Bound<'py, PyArray1<f32>>> {
    let sums = sums.readonly();
    let flat = sums.as_slice()?;
    if flat.len() % 2 != 0 {
        return Err(PyValueError::new_err(
            "sums come in pairs: an even length is needed",
        ));
    }
    let values = flat
        .chunks_exact(2)
        .map(|p| vicinity::cpu::finalize::ratio([p[0], p[1]]))
        .collect();
    Ok(PyArray1::from_vec(py, values))
}

/// The box (inclusive x, y, z ranges) a task reads to compute the brick `core` (inclusive ranges)
/// of a grid of `whole` for these options on `spacing`: `core` grown by the halo, clipped.
#[pyfunction]
fn grown(
    core: [[usize; 2]; 3],
    whole: [usize; 3],
    spacing: [f64; 3],
    options: &Bound<'_, PyDict>,
) -> PyResult<[[usize; 2]; 3]> {
    let fits = (0..3).all(|a| core[a][0] <= core[a][1] && core[a][1] < whole[a]);
    if !fits {
        return Err(PyValueError::new_err(format!(
            "brick {core:?} is not a box of a grid of {whole:?}"
        )));
    }
    let halo = vicinity::brick::halo(&params(options)?, spacing).map_err(py_error)?;
    Ok(vicinity::grid::Brick::around(core, whole, halo).grown)
}

/// The halo (x, y, z voxels) a brick needs for these options on `spacing`.
#[pyfunction]
fn halo(spacing: [f64; 3], options: &Bound<'_, PyDict>) -> PyResult<[usize; 3]> {
    vicinity::brick::halo(&params(options)?, spacing).map_err(py_error)
}

/// Ẽ at `points` (N × 3 physical (x, y, z) positions, flat) on the isosurface of `iso` of the
/// volume `samples` (x fastest, `dims`, `spacing`) with its light volume `light`, by the
/// renderers' lookup (`vicinity::cpu::render::light_at`).
#[pyfunction]
fn light_at<'py>(
    py: Python<'py>,
    samples: &Bound<'py, PyUntypedArray>,
    dims: [usize; 3],
    spacing: [f64; 3],
    light: &Bound<'py, PyArray1<f32>>,
    iso: f64,
    points: &Bound<'py, PyArray1<f32>>,
) -> PyResult<Bound<'py, PyArray1<f32>>> {
    let volume = volume(samples, dims, spacing)?;
    let light = light.readonly().as_slice()?.to_vec();
    let points: Vec<[f32; 3]> = points
        .readonly()
        .as_slice()?
        .chunks_exact(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    let values = py.detach(|| {
        unpanicked(|| {
            let scene = vicinity::render::Scene::new(&volume, Some(&light))?;
            vicinity::cpu::render::light_at(&scene, iso, &points)
        })
    });
    Ok(PyArray1::from_vec(py, settle(values)?))
}

fn geometry_dict<'py>(py: Python<'py>, g: &Geometry) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("spacing", g.spacing)?;
    d.set_item("origin", g.origin)?;
    d.set_item("direction", g.axes)?;
    d.set_item("space", g.space.clone())?;
    match g.nifti_codes {
        Some([qform, sform]) => {
            let codes = PyDict::new(py);
            codes.set_item("qform", qform)?;
            codes.set_item("sform", sform)?;
            d.set_item("codes", codes)?;
        }
        None => d.set_item("codes", py.None())?,
    }
    Ok(d)
}

/// Reads a volume file or DICOM folder: (samples flat x fastest, (x, y, z) sizes, geometry);
/// `frame` chooses a 4-D file's frame, `series` a folder's DICOM series (its UID, or its start
/// or end).
#[pyfunction]
#[pyo3(signature = (path, frame=None, series=None))]
fn read<'py>(
    py: Python<'py>,
    path: std::path::PathBuf,
    frame: Option<usize>,
    series: Option<String>,
) -> PyResult<(Bound<'py, PyAny>, [usize; 3], Bound<'py, PyDict>)> {
    let options = vicinity::io::ReadOptions { frame, series };
    let volume = py
        .detach(|| vicinity::io::read_with(&path, &options))
        .map_err(py_error)?;
    let dims = volume.dims();
    let geometry = geometry_dict(py, &volume.geometry)?;
    let array = match volume.into_samples() {
        Samples::U8(v) => PyArray1::from_vec(py, v).into_any(),
        Samples::I8(v) => PyArray1::from_vec(py, v).into_any(),
        Samples::U16(v) => PyArray1::from_vec(py, v).into_any(),
        Samples::I16(v) => PyArray1::from_vec(py, v).into_any(),
        Samples::U32(v) => PyArray1::from_vec(py, v).into_any(),
        Samples::I32(v) => PyArray1::from_vec(py, v).into_any(),
        Samples::F32(v) => PyArray1::from_vec(py, v).into_any(),
        Samples::F64(v) => PyArray1::from_vec(py, v).into_any(),
    };
    Ok((array, dims, geometry))
}

/// Writes samples (flat, x fastest) of (x, y, z) sizes with a geometry, in the format the name
/// gives (the same safe, atomic publishing as the command line).
#[pyfunction]
#[pyo3(signature = (path, samples, dims, spacing, origin, axes, space, codes, gzip))]
#[allow(clippy::too_many_arguments)]
fn write(
    py: Python<'_>,
    path: std::path::PathBuf,
    samples: &Bound<'_, PyUntypedArray>,
    dims: [usize; 3],
    spacing: [f64; 3],
    origin: [f64; 3],
    axes: [[f64; 3]; 3],
    space: Option<String>,
    codes: Option<[i16; 2]>,
    gzip: bool,
) -> PyResult<()> {
    let geometry = Geometry {
        spacing,
        origin,
        axes,
        space,
        nifti_codes: codes,
    };
    let volume = Volume::new(dims, self::samples(samples)?, geometry).map_err(py_error)?;
    py.detach(|| {
        vicinity::io::Format::for_output_gzip(&path, gzip)?;
        vicinity::io::check_output(&path, dims, &volume.geometry, gzip)?;
        vicinity::io::write(&path, &volume, gzip)
    })
    .map_err(py_error)
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(compute, m)?)?;
    m.add_function(wrap_pyfunction!(engine, m)?)?;
    m.add_function(wrap_pyfunction!(light_at, m)?)?;
    m.add_function(wrap_pyfunction!(compute_brick, m)?)?;
    m.add_function(wrap_pyfunction!(shard_sums, m)?)?;
    m.add_function(wrap_pyfunction!(finish, m)?)?;
    m.add_function(wrap_pyfunction!(halo, m)?)?;
    m.add_function(wrap_pyfunction!(grown, m)?)?;
    m.add_function(wrap_pyfunction!(read, m)?)?;
    m.add_function(wrap_pyfunction!(write, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
