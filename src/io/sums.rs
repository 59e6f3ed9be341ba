//! The partial sums of a direction shard (`vicinity compute --shard I/N --sums FILE`), which
//! `vicinity merge` adds up and finishes. A small format of its own:
//!
//! ```text
//! VICINITY-SUMS 1
//! dims: 256 256 113
//! spacing: 1.0 1.0 2.0
//! origin: 0.0 0.0 0.0
//! axes: 1.0 0.0 0.0 0.0 1.0 0.0 0.0 0.0 1.0
//! space: left-posterior-superior          (absent when the input declared none)
//! nifti codes: 1 1                         (absent unless the input was a NIfTI)
//! samples: i16 5c2a1f0e9b3d7a64           (type, FNV-1a 64 of the little-endian samples)
//! parameters: radius 100.0; occlusion partial; step heuristic …; needed All
//! directions: 642 0f1e2d3c4b5a6978         (count, FNV-1a 64 of the whole set's pairs)
//! shard: 2/8
//! part: 5/64 512 512 512                   (only for one brick's part: index/count, brick size)
//! box: 512 1023 0 511 0 511                (only with part: the brick's core, inclusive x y z)
//! overlaps: 4:0f1e2d3c4b5a6978 6:…         (only with part: per neighbouring brick, FNV-1a 64 of
//!                                            the samples both grown bricks hold; `none` if none)
//! backend: cpu
//!
//! <2 f64 little-endian per voxel (of the box, for a part), Σ L·c then Σ L_max·c, x fastest>
//! ```
//!
//! The header is text, one `key: value` per line, ended by an empty line; every number is
//! written so that it reads back exactly. Shards of one run agree on every line but `shard`,
//! `part`, `box` and `backend` (and, for parts, `samples`, a digest of the brick's own grown
//! samples, which parts of one brick share, and `overlaps`); [`check_shards`] refuses any other
//! mix, and parts of neighbouring bricks whose digests of their shared samples differ (parts of
//! different volumes of one size, or of a volume changed between the runs).

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::volume::{checked_voxel_count, checked_voxel_count_within, Geometry, Volume};

const MAGIC: &str = "VICINITY-SUMS 1";
/// Longest header read before the data.
const MAX_HEADER: usize = 1 << 16;

/// A shard's sums and what they were computed from.
#[derive(Debug, Clone, PartialEq)]
pub struct ShardSums {
    pub dims: [usize; 3],
    pub geometry: Geometry,
    /// The sample type and a digest of the samples: shards of one volume.
    pub samples: String,
    /// The resolved parameters, as one line.
    pub parameters: String,
    /// The whole direction set: its size and a digest of its pairs.
    pub directions: String,
    /// This shard: index (from 0) and count.
    pub shard: [usize; 2],
    /// The brick these sums cover, for one brick's part of a bricked run.
    pub part: Option<BrickPart>,
    pub backend: String,
    /// For a brick's part: each neighbouring brick ([`crate::grid::BrickPlan::neighbours`])
    /// and the digest of the samples both grown bricks hold (empty for a whole-grid shard).
    pub overlaps: Vec<(usize, u64)>,
    /// Σ L·c and Σ L_max·c per voxel (of the part's box), x fastest.
    pub sums: Vec<[f64; 2]>,
}

/// Which brick of a bricked run a sums file covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BrickPart {
    /// The brick's index in [`crate::grid::Brick::plan`]'s order, from 0, and the plan's count.
    pub index: usize,
    pub count: usize,
    /// The plan's brick size.
    pub size: [usize; 3],
    /// The brick's core in the whole grid (inclusive).
    pub core: crate::grid::Bounds,
}

impl BrickPart {
    /// The voxels of its core.
    pub fn voxels(&self) -> usize {
        self.core.iter().map(|[lo, hi]| hi + 1 - lo).product()
    }
}

impl ShardSums {
    /// Shard `shard` (index, count) of `directions` over `volume` with `params`, computed on
    /// `backend`: its sums and the header lines that identify the run.
    pub fn of(
        volume: &Volume,
        params: &crate::params::Params,
        directions: &crate::directions::DirectionSet,
        shard: [usize; 2],
        backend: crate::params::Backend,
        sums: Vec<[f64; 2]>,
    ) -> Result<ShardSums> {
        let samples = samples_digest(volume);
        ShardSums::with_samples(volume, samples, params, directions, shard, backend, sums)
    }

    /// As [`ShardSums::of`], with the `samples` line given.
    fn with_samples(
        volume: &Volume,
        samples: String,
        params: &crate::params::Params,
        directions: &crate::directions::DirectionSet,
        shard: [usize; 2],
        backend: crate::params::Backend,
        sums: Vec<[f64; 2]>,
    ) -> Result<ShardSums> {
        let resolved = params.resolve(volume.spacing())?;
        Ok(ShardSums {
            dims: volume.dims(),
            geometry: volume.geometry.clone(),
            samples,
            parameters: format!(
                "radius {:?}; occlusion {}; step heuristic {:?}; needed {:?}",
                resolved.radius,
                params.occlusion.name(),
                params.step_heuristic,
                params.needed
            ),
            directions: directions_digest(directions.pairs()),
            shard,
            part: None,
            backend: backend.name().to_string(),
            overlaps: Vec::new(),
            sums,
        })
    }

    /// As [`ShardSums::of`] for brick `index` of `plan`: `grown` is the brick's sub-volume (its
    /// grown box), `geometry` the whole grid's, `sums` the core's.
    #[allow(clippy::too_many_arguments)]
    pub fn of_part(
        grown: &Volume,
        plan: &crate::grid::BrickPlan,
        index: usize,
        geometry: &Geometry,
        params: &crate::params::Params,
        directions: &crate::directions::DirectionSet,
        shard: [usize; 2],
        backend: crate::params::Backend,
        sums: Vec<[f64; 2]>,
    ) -> Result<ShardSums> {
        let bytes = grown.samples().to_bytes(false);
        let ty = grown.samples().scalar_type();
        let samples = format!("{} brick {:016x}", ty.name(), fnv(FNV_START, &bytes));
        let mut out =
            ShardSums::with_samples(grown, samples, params, directions, shard, backend, sums)?;
        let brick = plan.get(index);
        out.dims = plan.whole();
        out.geometry = geometry.clone();
        out.part = Some(BrickPart {
            index,
            count: plan.len(),
            size: plan.size(),
            core: brick.core,
        });
        out.overlaps = plan
            .neighbours(index)
            .into_iter()
            .filter_map(|n| {
                let shared = crate::grid::overlap(&brick.grown, &plan.get(n).grown)?;
                Some((n, box_digest(&bytes, ty.size(), &brick.grown, &shared)))
            })
            .collect();
        Ok(out)
    }
}

const FNV_START: u64 = 0xcbf2_9ce4_8422_2325;

/// The FNV-1a digest of the samples in `shared` (whole-grid bounds inside `grown`), of `bytes`:
/// the little-endian samples of the box `grown`, `size` bytes each, x fastest.
fn box_digest(
    bytes: &[u8],
    size: usize,
    grown: &crate::grid::Bounds,
    shared: &crate::grid::Bounds,
) -> u64 {
    let extent = |a: usize| grown[a][1] + 1 - grown[a][0];
    let [nx, ny] = [extent(0), extent(1)];
    debug_assert_eq!(
        bytes.len(),
        nx * ny * extent(2) * size,
        "the grown box's samples"
    );
    let x = (shared[0][0] - grown[0][0]) * size..(shared[0][1] + 1 - grown[0][0]) * size;
    let mut h = FNV_START;
    for z in shared[2][0]..=shared[2][1] {
        for y in shared[1][0]..=shared[1][1] {
            let row = ((z - grown[2][0]) * ny + (y - grown[1][0])) * nx * size;
            h = fnv(h, &bytes[row + x.start..row + x.end]);
        }
    }
    h
}

/// FNV-1a, 64 bits, of `bytes` after the bytes that gave `h` ([`FNV_START`] for none).
fn fnv<'a>(h: u64, bytes: impl IntoIterator<Item = &'a u8>) -> u64 {
    bytes
        .into_iter()
        .fold(h, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// The `samples` line for `volume`: its type and the digest of its samples.
fn samples_digest(volume: &Volume) -> String {
    let s = volume.samples();
    let digest = fnv(FNV_START, &s.to_bytes(false));
    format!("{} {digest:016x}", s.scalar_type().name())
}

/// The `directions` line for a direction set of `pairs`.
fn directions_digest(pairs: &[glam::DVec3]) -> String {
    let bytes: Vec<u8> = pairs
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .flat_map(|c| c.to_le_bytes())
        .collect();
    format!("{} {:016x}", 2 * pairs.len(), fnv(FNV_START, &bytes))
}

fn numbers<T: std::fmt::Debug>(values: &[T]) -> String {
    values
        .iter()
        .map(|v| format!("{v:?}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Writes `shard` to `path` atomically (a temporary beside it, renamed when complete).
pub fn write(path: &Path, shard: &ShardSums) -> Result<()> {
    let g = &shard.geometry;
    let mut header = format!(
        "{MAGIC}\ndims: {}\nspacing: {}\norigin: {}\naxes: {}\n",
        numbers(&shard.dims),
        numbers(&g.spacing),
        numbers(&g.origin),
        numbers(&g.axes.concat())
    );
    if let Some(space) = &g.space {
        header += &format!("space: {space}\n");
    }
    if let Some(codes) = g.nifti_codes {
        header += &format!("nifti codes: {}\n", numbers(&codes));
    }
    header += &format!(
        "samples: {}\nparameters: {}\ndirections: {}\nshard: {}/{}\n",
        shard.samples, shard.parameters, shard.directions, shard.shard[0], shard.shard[1],
    );
    if let Some(p) = &shard.part {
        header += &format!(
            "part: {}/{} {}\nbox: {}\n",
            p.index,
            p.count,
            numbers(&p.size),
            numbers(&p.core.concat())
        );
        let overlaps: Vec<String> = shard
            .overlaps
            .iter()
            .map(|(n, d)| format!("{n}:{d:016x}"))
            .collect();
        header += &match overlaps.is_empty() {
            true => "overlaps: none\n".to_string(),
            false => format!("overlaps: {}\n", overlaps.join(" ")),
        };
    }
    header += &format!("backend: {}\n\n", shard.backend);
    crate::io::write_atomic(path, |w| {
        w.write_all(header.as_bytes())?;
        let mut data = Vec::with_capacity(shard.sums.len() * 16);
        for s in &shard.sums {
            data.extend_from_slice(&s[0].to_le_bytes());
            data.extend_from_slice(&s[1].to_le_bytes());
        }
        w.write_all(&data)
    })
}

/// Reads a shard's sums, refusing a file that is not one, a truncated or overlong data part, and
/// sums that are negative or not finite.
pub fn read(path: &Path) -> Result<ShardSums> {
    let (file, _) = open_regular(path)?;
    let mut bytes = Vec::new();
    use std::io::Read;
    (&file)
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    parse(path, &bytes, true)
}

/// A sums file from its bytes, as [`read`] parses it (`path` names it in errors): for fuzzing.
pub fn read_bytes(path: &Path, bytes: &[u8]) -> Result<ShardSums> {
    parse(path, bytes, true)
}

/// The file at `path` and its length, refused unless it is a regular file (a FIFO would block
/// a merge forever, a directory is no sums file).
fn open_regular(path: &Path) -> Result<(std::fs::File, u64)> {
    let not_regular = || {
        Error::format(
            path,
            "is not a regular file (a directory, a pipe or a device): not a sums file",
        )
    };
    // Checked before opening too: opening a FIFO blocks until something writes to it.
    if !std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .is_file()
    {
        return Err(not_regular());
    }
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let meta = file.metadata().map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(not_regular());
    }
    Ok((file, meta.len()))
}

/// As [`read`], without the sums (left empty): the header alone, from the file's first bytes, and
/// the data part's length checked from the file's length.
pub fn read_header(path: &Path) -> Result<ShardSums> {
    use std::io::Read;
    let mut head = Vec::new();
    let (file, len) = open_regular(path)?;
    file.take(MAX_HEADER as u64 + 2)
        .read_to_end(&mut head)
        .map_err(|e| Error::io(path, e))?;
    let mut shard = parse(path, &head, false)?;
    let end = head.windows(2).position(|w| w == b"\n\n").expect("parsed") as u64 + 2;
    let voxels = shard
        .part
        .map_or(shard.dims.iter().product(), |p| p.voxels());
    if len.saturating_sub(end) != voxels as u64 * 16 {
        return Err(Error::format(
            path,
            format!(
                "holds {} bytes of sums where {voxels} voxels need {} (truncated or not this size)",
                len.saturating_sub(end),
                voxels * 16
            ),
        ));
    }
    shard.sums = Vec::new();
    Ok(shard)
}

/// A sums file's header lines, by key, with the errors naming the file.
struct Header<'a> {
    path: &'a Path,
    fields: std::collections::HashMap<&'a str, &'a str>,
}

/// `N` whitespace-separated values.
fn values<T: std::str::FromStr, const N: usize>(s: &str) -> Option<[T; N]> {
    let parts: Vec<T> = s
        .split_whitespace()
        .map(|x| x.parse().ok())
        .collect::<Option<_>>()?;
    parts.try_into().ok()
}

/// `I/N` with I < N.
fn fraction(s: &str) -> Option<[usize; 2]> {
    s.split_once('/')
        .and_then(|(i, n)| Some([i.parse().ok()?, n.parse().ok()?]))
        .filter(|&[i, n]| i < n)
}

impl<'a> Header<'a> {
    /// The header of `bytes` (up to the empty line, which ends at the returned offset).
    fn parse(path: &'a Path, bytes: &'a [u8]) -> Result<(Header<'a>, usize)> {
        let bad = |m: &str| Error::format(path, format!("not a vicinity sums file ({m})"));
        let end = bytes
            .windows(2)
            .take(MAX_HEADER)
            .position(|w| w == b"\n\n")
            .ok_or_else(|| bad("no header ending in an empty line"))?;
        let header = std::str::from_utf8(&bytes[..end]).map_err(|_| bad("header is not text"))?;
        let mut lines = header.lines();
        if lines.next() != Some(MAGIC) {
            return Err(bad(&format!("it does not start with {MAGIC:?}")));
        }
        let mut fields = std::collections::HashMap::new();
        for line in lines {
            let (key, value) = line.split_once(": ").ok_or_else(|| {
                Error::format(path, format!("header line {line:?} is not `key: value`"))
            })?;
            if fields.insert(key, value).is_some() {
                return Err(Error::format(
                    path,
                    format!("header has two {key:?} lines: which one is meant?"),
                ));
            }
        }
        Ok((Header { path, fields }, end + 2))
    }

    fn bad(&self, message: String) -> Error {
        Error::format(self.path, message)
    }

    fn field(&self, key: &str) -> Result<&'a str> {
        self.fields
            .get(key)
            .copied()
            .ok_or_else(|| self.bad(format!("header has no {key:?} line")))
    }

    fn of(&self, key: &str, what: &str) -> Error {
        self.bad(format!("header {key:?}: expected {what}"))
    }

    fn geometry(&self) -> Result<Geometry> {
        let of = |key, what| self.of(key, what);
        let axes: [f64; 9] =
            values(self.field("axes")?).ok_or_else(|| of("axes", "nine numbers"))?;
        let geometry = Geometry {
            spacing: values(self.field("spacing")?)
                .ok_or_else(|| of("spacing", "three numbers"))?,
            origin: values(self.field("origin")?).ok_or_else(|| of("origin", "three numbers"))?,
            axes: [0, 1, 2].map(|a| [axes[3 * a], axes[3 * a + 1], axes[3 * a + 2]]),
            space: self.fields.get("space").map(|s| s.to_string()),
            nifti_codes: match self.fields.get("nifti codes") {
                Some(s) => Some(values(s).ok_or_else(|| of("nifti codes", "two codes"))?),
                None => None,
            },
        };
        geometry.validate().map_err(|e| self.bad(e.to_string()))?;
        Ok(geometry)
    }

    /// The brick part of a grid of `dims`, where the header has one.
    fn part(&self, dims: [usize; 3]) -> Result<Option<BrickPart>> {
        let Some(line) = self.fields.get("part") else {
            return Ok(None);
        };
        let of_part = || self.of("part", "I/N and three brick sizes, with a box");
        let (index, size) = line.split_once(' ').ok_or_else(of_part)?;
        let [index, count] = fraction(index).ok_or_else(of_part)?;
        let size: [usize; 3] = values(size).ok_or_else(of_part)?;
        let b: [usize; 6] =
            values(self.field("box")?).ok_or_else(|| self.of("box", "six bounds"))?;
        let core = [[b[0], b[1]], [b[2], b[3]], [b[4], b[5]]];
        if (0..3).any(|a| core[a][0] > core[a][1] || core[a][1] >= dims[a]) {
            return Err(self.of("box", "bounds inside the grid"));
        }
        Ok(Some(BrickPart {
            index,
            count,
            size,
            core,
        }))
    }

    /// A part's `overlaps`: up to 26 neighbouring bricks of a plan of `count`, each once, and
    /// their digests.
    fn overlaps(&self, count: usize) -> Result<Vec<(usize, u64)>> {
        let line = self.field("overlaps")?;
        let of = || {
            self.of(
                "overlaps",
                "`none` or up to 26 BRICK:DIGEST, each brick once",
            )
        };
        if line == "none" {
            return Ok(Vec::new());
        }
        let mut out = Vec::new();
        for item in line.split(' ') {
            let (n, d) = item.split_once(':').ok_or_else(of)?;
            let n: usize = n.parse().map_err(|_| of())?;
            let d = u64::from_str_radix(d, 16).map_err(|_| of())?;
            if n >= count || out.len() == 26 || out.iter().any(|&(m, _)| m == n) {
                return Err(of());
            }
            out.push((n, d));
        }
        Ok(out)
    }
}

/// A sums file from its bytes; with `with_data`, the sums too (else the bytes may stop after
/// the header).
fn parse(path: &Path, bytes: &[u8], with_data: bool) -> Result<ShardSums> {
    let (header, start) = Header::parse(path, bytes)?;
    let bad = |m: String| header.bad(m);
    let dims: [usize; 3] =
        values(header.field("dims")?).ok_or_else(|| header.of("dims", "three sizes"))?;
    let n = checked_voxel_count_within(dims, crate::volume::MAX_BRICKED_VOXELS)
        .map_err(|e| bad(e.to_string()))?;
    let geometry = header.geometry()?;
    let shard =
        fraction(header.field("shard")?).ok_or_else(|| header.of("shard", "I/N with 0 ≤ I < N"))?;
    let part = header.part(dims)?;
    if part.is_none() {
        checked_voxel_count(dims).map_err(|e| bad(e.to_string()))?;
    }
    let n = part.map_or(n, |p| p.voxels());
    let overlaps = match part {
        Some(p) => header.overlaps(p.count)?,
        None => Vec::new(),
    };
    let mut out = ShardSums {
        dims,
        geometry,
        samples: header.field("samples")?.to_string(),
        parameters: header.field("parameters")?.to_string(),
        directions: header.field("directions")?.to_string(),
        shard,
        part,
        backend: header.field("backend")?.to_string(),
        overlaps,
        sums: Vec::new(),
    };
    if with_data {
        out.sums = sums_of(path, &bytes[start.min(bytes.len())..], n)?;
    }
    Ok(out)
}

/// The `n` pairs of sums of a data part (16 bytes each), each finite and not negative.
fn sums_of(path: &Path, data: &[u8], n: usize) -> Result<Vec<[f64; 2]>> {
    let bad = |m: String| Error::format(path, m);
    if data.len() != n * 16 {
        return Err(bad(format!(
            "holds {} bytes of sums where {n} voxels need {} (truncated or not this size)",
            data.len(),
            n * 16
        )));
    }
    let mut sums = Vec::with_capacity(n);
    for (i, chunk) in data.chunks_exact(16).enumerate() {
        let at = |k: usize| f64::from_le_bytes(chunk[8 * k..8 * k + 8].try_into().unwrap());
        let s = [at(0), at(1)];
        // Each direction's L·c is at most its L_max·c, and both are added in one order, so
        // the first sum never exceeds the second (rounding is monotone).
        if !(s.iter().all(|x| x.is_finite() && *x >= 0.0) && s[0] <= s[1]) {
            return Err(bad(format!(
                "voxel {i} has sums {s:?}: sums are finite, not negative, and Σ L·c ≤ Σ L_max·c"
            )));
        }
        sums.push(s);
    }
    Ok(sums)
}

/// Checks that `shards` (read from `paths`, with or without their sums) are the shards of one
/// run, each once and none missing, and returns them in order: shard order, or for a bricked
/// run's parts, brick by brick in the plan's order and shard order within each brick. Parts must
/// be every brick of one plan (each box the plan's), and the parts of one brick must share its
/// samples' digest.
pub fn check_shards(shards: Vec<(PathBuf, ShardSums)>) -> Result<Vec<(PathBuf, ShardSums)>> {
    let Some((first_path, first)) = shards.first() else {
        return Err(Error::InvalidParameter("no sums files given".into()));
    };
    check_one_run(&shards)?;
    let count = first.shard[1];
    let plan = plan_of(first);
    let bricks = check_plan(first_path, first)?;
    let name = |part: usize, shard: usize| match plan {
        None => format!("shard {shard}/{count}"),
        Some((bricks, _)) => format!("brick {part}/{bricks}, shard {shard}/{count}"),
    };
    // Each file's place in the plan, brick by brick and shard by shard; the places are
    // sorted, not slotted, so a header claiming 10¹² bricks allocates nothing.
    let mut placed = Vec::with_capacity(shards.len());
    for (path, s) in shards {
        let part = s.part.map_or(0, |p| p.index);
        if let Some(plan) = &bricks {
            if s.part.map(|p| p.core) != Some(plan.get(part).core) {
                return Err(Error::format(
                    &path,
                    format!("covers a box that is not brick {part} of its plan"),
                ));
            }
        }
        placed.push(((part, s.shard[0]), (path, s)));
    }
    placed.sort_by_key(|(at, _)| *at);
    for pair in placed.windows(2) {
        let ((at, (other, o)), (next, (path, s))) = (&pair[0], &pair[1]);
        if at == next {
            return Err(Error::format(
                path,
                format!(
                    "is {}, as {} is: each shard once",
                    name(at.0, at.1),
                    other.display()
                ),
            ));
        }
        if at.0 == next.0 && o.samples != s.samples {
            return Err(Error::format(
                path,
                format!(
                    "is not a part of the same run as {} (another volume in brick {})",
                    other.display(),
                    at.0
                ),
            ));
        }
    }
    let total = bricks.map_or(1, |p| p.len()).saturating_mul(count);
    if placed.len() < total {
        // The places with no file, in order: the first few named.
        const NAMED: usize = 10;
        let mut missing = Vec::new();
        let mut given = placed.iter().map(|(at, _)| at.0 * count + at.1).peekable();
        for i in 0..total {
            if given.peek() == Some(&i) {
                given.next();
                continue;
            }
            missing.push(match plan {
                None => i.to_string(),
                Some(_) => name(i / count, i % count),
            });
            if missing.len() == NAMED {
                break;
            }
        }
        let unnamed = total - placed.len() - missing.len();
        let more = match unnamed {
            0 => String::new(),
            n => format!(" and {n} more"),
        };
        let what = if plan.is_some() { "parts" } else { "shards" };
        return Err(Error::InvalidParameter(format!(
            "{} of {total} {what} given; missing: {}{more}",
            placed.len(),
            missing.join(", ")
        )));
    }
    let placed: Vec<(PathBuf, ShardSums)> = placed.into_iter().map(|(_, file)| file).collect();
    if plan.is_some() {
        check_overlaps(&placed)?;
    }
    Ok(placed)
}

/// Refuses parts of neighbouring bricks that hold different samples where their grown boxes
/// overlap: parts computed from different volumes of one size (or from a volume changed between
/// the runs). `parts` are every part of a plan, in brick order.
fn check_overlaps(parts: &[(PathBuf, ShardSums)]) -> Result<()> {
    let brick = |s: &ShardSums| s.part.map_or(0, |p| p.index);
    // The first shard of each brick, by brick (the shards of one brick hold the same samples).
    let firsts: Vec<&(PathBuf, ShardSums)> = parts
        .chunk_by(|a, b| brick(&a.1) == brick(&b.1))
        .map(|group| &group[0])
        .collect();
    for (path, s) in &firsts {
        let a = brick(s);
        for &(b, digest) in &s.overlaps {
            let Ok(at) = firsts.binary_search_by_key(&b, |(_, t)| brick(t)) else {
                continue;
            };
            let (other, t) = firsts[at];
            if !t.overlaps.contains(&(a, digest)) {
                return Err(Error::format(
                    path,
                    format!(
                        "is not a part of the same volume as {}: bricks {a} and {b} hold different \
                         samples where they overlap (parts of another volume of this size, or \
                         of one changed between the runs)",
                        other.display()
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// A bricked run's plan (bricks, brick size), from a part's header.
fn plan_of(s: &ShardSums) -> Option<(usize, [usize; 3])> {
    s.part.map(|p| (p.count, p.size))
}

/// Refuses a file that is not of the same run as the first: another grid, geometry, volume
/// (for a bricked run's parts, another sample type), parameters, direction set, shard count or
/// brick plan.
fn check_one_run(shards: &[(PathBuf, ShardSums)]) -> Result<()> {
    let (first_path, first) = &shards[0];
    let sample_type = |s: &ShardSums| s.samples.split(' ').next().unwrap_or("").to_string();
    let plan = plan_of(first);
    for (path, s) in &shards[1..] {
        let volume = match plan {
            None => s.samples != first.samples,
            Some(_) => sample_type(s) != sample_type(first),
        };
        let differs = [
            ("grid size", s.dims != first.dims),
            ("geometry", s.geometry != first.geometry),
            ("volume", volume),
            ("set of parameters", s.parameters != first.parameters),
            ("direction set", s.directions != first.directions),
            ("shard count", s.shard[1] != first.shard[1]),
            ("brick plan", plan_of(s) != plan),
        ];
        if let Some((what, _)) = differs.iter().find(|(_, d)| *d) {
            return Err(Error::format(
                path,
                format!(
                    "is not a shard of the same run as {} (another {what})",
                    first_path.display()
                ),
            ));
        }
    }
    Ok(())
}

/// The first file's brick plan (None for whole-grid shards), checked against the brick count
/// it states.
fn check_plan(first_path: &Path, first: &ShardSums) -> Result<Option<crate::grid::BrickPlan>> {
    let Some((bricks, size)) = plan_of(first) else {
        return Ok(None);
    };
    let plan = crate::grid::BrickPlan::new(first.dims, size, [0; 3])?;
    if plan.len() != bricks {
        return Err(Error::format(
            first_path,
            format!(
                "says its plan has {bricks} bricks; bricks of {size:?} cut the grid into {}",
                plan.len()
            ),
        ));
    }
    Ok(Some(plan))
}

/// Finishes a bricked run's parts (checked by [`check_shards`], read with or without their
/// sums) into `sink`, one brick at a time: each brick's shards are read, added in shard order
/// and divided, and the brick's light goes to its box (`sink(values, core)`, as
/// [`crate::io::bricked::BrickedOutput::write_box`] takes them). `cancel` stops it before the
/// next file.
pub fn merge_parts(
    parts: &[(PathBuf, ShardSums)],
    cancel: Option<&crate::cancel::Cancel>,
    sink: &mut dyn FnMut(&[f32], crate::grid::Bounds) -> Result<()>,
) -> Result<()> {
    for brick in parts.chunk_by(|a, b| a.1.part.map(|p| p.index) == b.1.part.map(|p| p.index)) {
        let part = brick[0].1.part.expect("parts");
        let light = merge_group(brick, part.voxels(), cancel)?;
        sink(&light, part.core)?;
    }
    Ok(())
}

/// Adds the sums of `shards` (checked by [`check_shards`], read with or without their sums, in
/// shard order), one file at a time, and takes the ratio: the light volume of the whole run.
pub fn merge(
    shards: &[(PathBuf, ShardSums)],
    cancel: Option<&crate::cancel::Cancel>,
) -> Result<crate::volume::LightVolume> {
    let first = &shards[0].1;
    let voxels = crate::volume::checked_voxel_count(first.dims)?;
    Ok(crate::volume::LightVolume {
        dims: first.dims,
        geometry: first.geometry.clone(),
        values: merge_group(shards, voxels, cancel)?,
    })
}

/// Ẽ of the `voxels` voxels that the files of `group` (one brick's shards, or the whole grid's)
/// hold sums of: each file read in turn (checked unchanged since its header was read) and added
/// into one total, which must stay finite (each file's sums are finite and Σ L·c ≤ Σ L_max·c;
/// their totals overflow only where the files are not one run's).
fn merge_group(
    group: &[(PathBuf, ShardSums)],
    voxels: usize,
    cancel: Option<&crate::cancel::Cancel>,
) -> Result<Vec<f32>> {
    let mut total = vec![[0.0f64; 2]; voxels];
    for (path, header) in group {
        crate::cancel::check(cancel)?;
        let s = read(path)?;
        let unchanged = s.part == header.part
            && s.shard == header.shard
            && s.samples == header.samples
            && s.parameters == header.parameters;
        if !unchanged || s.sums.len() != voxels {
            return Err(Error::format(path, "changed while it was being merged"));
        }
        for (t, p) in total.iter_mut().zip(&s.sums) {
            t[0] += p[0];
            t[1] += p[1];
        }
    }
    if let Some(i) = total.iter().position(|t| !t[1].is_finite()) {
        return Err(Error::format(
            &group[0].0,
            format!(
                "the sums of voxel {i} over {} files add up to {:?}, beyond the range of f64: \
                 these are not the shards of one run",
                group.len(),
                total[i]
            ),
        ));
    }
    Ok(crate::cpu::finalize::finalize(&total))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shard_reads_back_as_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("part.sums");
        let shard = ShardSums {
            dims: [2, 1, 3],
            geometry: Geometry {
                spacing: [0.1, 1.0 / 3.0, 2.5],
                origin: [-120.25, 1e-7, 3.0],
                axes: [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
                space: Some("right-anterior-superior".into()),
                nifti_codes: Some([2, 4]),
            },
            samples: "i16 0123456789abcdef".into(),
            parameters: "radius 100.0; occlusion partial".into(),
            directions: "642 fedcba9876543210".into(),
            shard: [3, 8],
            part: None,
            backend: "gpu".into(),
            overlaps: Vec::new(),
            sums: (0..6).map(|i| [i as f64 / 7.0, 1e300 * i as f64]).collect(),
        };
        write(&path, &shard).unwrap();
        assert_eq!(read(&path).unwrap(), shard);
        let plain = ShardSums {
            geometry: Geometry::default(),
            ..shard
        };
        write(&path, &plain).unwrap();
        assert_eq!(read(&path).unwrap(), plain);
        // A brick's part: the box's voxels only.
        let part = ShardSums {
            part: Some(BrickPart {
                index: 1,
                count: 2,
                size: [1, 1, 3],
                core: [[1, 1], [0, 0], [0, 2]],
            }),
            overlaps: vec![(0, 0x0123_4567_89ab_cdef)],
            sums: (0..3).map(|i| [i as f64, 2.0 * i as f64]).collect(),
            ..plain
        };
        write(&path, &part).unwrap();
        assert_eq!(read(&path).unwrap(), part);
        let header = read_header(&path).unwrap();
        assert_eq!(
            header,
            ShardSums {
                sums: Vec::new(),
                ..part
            }
        );
    }
}
