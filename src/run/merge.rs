//! Merging a sharded run: the partial sums files of every direction shard (or every brick
//! part) of one run, checked and added into its light volume, as `vicinity merge` does.

use std::path::PathBuf;

use super::{Outcome, Output};
use crate::cancel::Cancel;
use crate::error::{Error, Result};
use crate::io::sums::{self, ShardSums};
use crate::io::{self, bricked::BrickedOutput};
use crate::volume::{Geometry, LightVolume};

/// Peak memory of a merge: one total and one file (its bytes and its sums) at a time, of the
/// whole grid or of the largest brick, the light of that, and the whole light where it is
/// returned in memory.
fn memory_needed(shards: &[(PathBuf, ShardSums)], output: &Output) -> u64 {
    let grid = shards[0].1.dims.iter().map(|&n| n as u64).product::<u64>();
    let group = shards
        .iter()
        .map(|(_, s)| s.part.map_or(grid, |p| p.voxels() as u64))
        .max()
        .unwrap_or(0);
    let whole = match (output, shards[0].1.part) {
        (Output::Memory, Some(_)) => grid * 4,
        _ => 0,
    };
    group.saturating_mul(16 + 32 + 4).saturating_add(whole)
}

/// The merge of a sharded run, checked: [`Merge::run`] adds the shards and publishes the light.
///
/// ```no_run
/// use vicinity::run::{Merge, Output};
/// let files = vec!["0.sums".into(), "1.sums".into()];
/// let output = Output::Light { path: "light.nrrd".into(), gzip: false };
/// let merge = Merge::new(files, output)?;
/// merge.run()?;
/// # Ok::<(), vicinity::Error>(())
/// ```
pub struct Merge {
    /// The shards' headers, checked to be one run's, in the order they are added.
    shards: Vec<(PathBuf, ShardSums)>,
    output: Output,
    cancel: Option<Cancel>,
}

impl Merge {
    /// Checks the output's name and that it is none of `sums`, reads every file's header and
    /// checks that they are the shards of one run, each once and none missing (in any order;
    /// [`sums::check_shards`]), and that the output can hold the run's grid. Only headers are
    /// read; nothing is written. `output` is a light volume file or memory.
    pub fn new(sums: Vec<PathBuf>, output: Output) -> Result<Merge> {
        if let Output::Light { path, gzip } = &output {
            io::Format::for_output_gzip(path, *gzip)?;
            io::check_not_input(&io::output_files(path), &sums)?;
        }
        if !matches!(output, Output::Light { .. } | Output::Memory) {
            return Err(Error::InvalidParameter(
                "a merge writes a light volume to a file or to memory".into(),
            ));
        }
        let headers = sums
            .into_iter()
            .map(|path| Ok((path.clone(), sums::read_header(&path)?)))
            .collect::<Result<Vec<_>>>()?;
        let shards = sums::check_shards(headers)?;
        let first = &shards[0].1;
        crate::engine::check_memory(
            memory_needed(&shards, &output),
            crate::host::available_memory(),
        )?;
        match &output {
            // A bricked run's output is checked as it is created, in `run`.
            Output::Light { path, gzip } if first.part.is_none() => {
                io::check_output(path, first.dims, &first.geometry, *gzip)?
            }
            Output::Memory => {
                crate::volume::checked_voxel_count(first.dims)?;
            }
            _ => {}
        }
        Ok(Merge {
            shards,
            output,
            cancel: None,
        })
    }

    /// The merge with a cancel switch: once set, [`Merge::run`] stops before its next file (or
    /// brick) with [`Error::Cancelled`] and publishes nothing.
    pub fn with_cancel(mut self, cancel: Cancel) -> Merge {
        self.cancel = Some(cancel);
        self
    }

    /// The number of sums files.
    pub fn files(&self) -> usize {
        self.shards.len()
    }

    /// Whether the files are a bricked run's parts (merged one brick at a time).
    pub fn is_bricked(&self) -> bool {
        self.shards[0].1.part.is_some()
    }

    /// The run's grid.
    pub fn dims(&self) -> [usize; 3] {
        self.shards[0].1.dims
    }

    /// The run's geometry.
    pub fn geometry(&self) -> &Geometry {
        &self.shards[0].1.geometry
    }

    /// Reads the sums, adds them in shard order (a bricked run's brick by brick), takes the
    /// ratio and publishes the light volume whole, or returns it in [`Outcome::light`]. A file
    /// that changed since [`Merge::new`] read its header is refused.
    pub fn run(&self) -> Result<Outcome> {
        let start = std::time::Instant::now();
        let cancel = self.cancel.as_ref();
        let light = match (&self.output, self.is_bricked()) {
            (Output::Light { path, gzip }, true) => {
                let mut out = BrickedOutput::create(path, self.dims(), self.geometry(), *gzip)?;
                sums::merge_parts(&self.shards, cancel, &mut |v, core| out.write_box(v, core))?;
                out.finish()?;
                None
            }
            (_, true) => {
                let dims = self.dims();
                let mut values = vec![0.0f32; crate::volume::checked_voxel_count(dims)?];
                sums::merge_parts(&self.shards, cancel, &mut |v, core| {
                    crate::grid::paste_box(v, &mut values, dims, core);
                    Ok(())
                })?;
                Some(LightVolume {
                    dims,
                    geometry: self.geometry().clone(),
                    values,
                })
            }
            (output, false) => {
                let light = sums::merge(&self.shards, cancel)?;
                match output {
                    Output::Light { path, gzip } => {
                        io::write(path, &light.into_volume()?, *gzip)?;
                        None
                    }
                    _ => Some(light),
                }
            }
        };
        Ok(Outcome {
            seconds: start.elapsed().as_secs_f64(),
            light,
            ..Default::default()
        })
    }
}
