//! Facts of the machine a run meets, on the ground floor: how much memory this process can still
//! take (free memory, cgroup limits, the address-space limit), and bytes written for people.
//! The engine's memory check, the brick planner, `merge` and the GPU's error messages read them.

/// Memory this process can still take: Linux's MemAvailable, lowered to what the memory
/// limits of its cgroups leave ([`cgroup_headroom`]: v1 or v2, its own cgroup and every one
/// above it) and to what its address-space limit leaves ([`address_space_headroom`]). None
/// where none of them can be read (the check is then skipped).
pub fn available_memory() -> Option<u64> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok();
    let available = meminfo
        .as_deref()
        .and_then(|m| proc_number(m, "MemAvailable:", 1))
        .map(|kb| kb << 10);
    let own = std::fs::read_to_string("/proc/self/cgroup").unwrap_or_default();
    let cgroup = cgroup_headroom(std::path::Path::new("/sys/fs/cgroup"), &own);
    let address = address_space_headroom();
    [available, cgroup, address].into_iter().flatten().min()
}

/// What the process's address-space limit (`ulimit -v`, `prlimit --as`: Linux's RLIMIT_AS,
/// read from `/proc/self/limits`) leaves beyond the address space it maps now (`VmSize`). None
/// where no limit is set or either cannot be read. Past it an allocation fails, and Rust aborts.
pub fn address_space_headroom() -> Option<u64> {
    let limits = std::fs::read_to_string("/proc/self/limits").ok()?;
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let limit = proc_number(&limits, "Max address space", 3)?;
    let mapped_kb = proc_number(&status, "VmSize:", 1)?;
    Some(limit.saturating_sub(mapped_kb << 10))
}

/// The `field`-th whitespace-separated word, as a number, of the first line of a `/proc` file's
/// `text` that starts with `key` (None where there is none, or it is no number: "unlimited").
fn proc_number(text: &str, key: &str, field: usize) -> Option<u64> {
    text.lines()
        .find(|l| l.starts_with(key))?
        .split_whitespace()
        .nth(field)?
        .parse()
        .ok()
}

/// What the memory limits of a process's cgroups leave (limit − usage, the least over its own
/// cgroup and each above it), given where the cgroup filesystems are mounted (`root`) and the
/// process's `/proc/self/cgroup`: cgroup v2 (`memory.max`, `memory.current`, at `root` or at
/// `root/unified`) and v1 (`memory.limit_in_bytes`, `memory.usage_in_bytes` under
/// `root/memory`). A container that shows its own cgroup as the mount's root is read there.
/// None where no limit is set or none can be read.
pub fn cgroup_headroom(root: &std::path::Path, own: &str) -> Option<u64> {
    let number = |path: std::path::PathBuf| -> Option<u64> {
        std::fs::read_to_string(path).ok()?.trim().parse().ok()
    };
    // A v1 "no limit" is a page-rounded 2⁶³ − 1.
    let limited = |limit: u64| limit < 1 << 62;
    let mut least: Option<u64> = None;
    let mut consider = |dir: std::path::PathBuf, v1: bool| {
        let (limit, usage) = match v1 {
            true => ("memory.limit_in_bytes", "memory.usage_in_bytes"),
            false => ("memory.max", "memory.current"),
        };
        if let (Some(max), Some(used)) = (number(dir.join(limit)), number(dir.join(usage))) {
            if limited(max) {
                let left = max.saturating_sub(used);
                least = Some(least.map_or(left, |l| l.min(left)));
            }
        }
    };
    for line in own.lines() {
        let mut fields = line.splitn(3, ':');
        let (_, controllers, path) = match (fields.next(), fields.next(), fields.next()) {
            (Some(id), Some(c), Some(p)) => (id, c, p),
            _ => continue,
        };
        let v1 = controllers.split(',').any(|c| c == "memory");
        if !v1 && !controllers.is_empty() {
            continue;
        }
        let mounts = match v1 {
            true => vec![root.join("memory")],
            false => vec![root.to_path_buf(), root.join("unified")],
        };
        for mount in mounts {
            // The cgroup and each one above it, up to the mount's root.
            let mut dir = std::path::PathBuf::from(path.trim_start_matches('/'));
            loop {
                consider(mount.join(&dir), v1);
                if !dir.pop() {
                    break;
                }
            }
        }
    }
    least
}

/// Bytes as a short figure with a binary unit.
pub fn human(bytes: u64) -> String {
    let units = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut value = bytes as f64;
    let mut unit = 0;
    while value >= 1024.0 && unit + 1 < units.len() {
        value /= 1024.0;
        unit += 1;
    }
    format!("{value:.1} {}", units[unit])
}
