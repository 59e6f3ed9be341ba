//! Sweeps a CT phantom a given number of times with one CPU walk, for counting the instructions
//! a walk executes per voxel where its speed cannot be measured (aarch64 under qemu-user: see
//! `scripts/walk-instructions.sh`, which runs this with two sweep counts and takes the
//! difference, so that everything but the sweeps cancels out).
//!
//! `cargo run --release --example sweep_count -- lockstep-portable 48 3`

use glam::DVec3;
use vicinity::cpu::sums::Sums;
use vicinity::cpu::sweep::{Sweeper, Walk};
use vicinity::field::Field;
use vicinity::{Params, Radius};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [walk, edge, sweeps] = args.as_slice() else {
        return Err("usage: sweep_count WALK EDGE SWEEPS".into());
    };
    let walk: Walk = walk.parse()?;
    if !Walk::supported().contains(&walk) {
        return Err(format!("{walk} is not supported on this CPU").into());
    }
    let volume = vicinity::synthetic::phantom(edge.parse()?);
    let field = Field::new(&volume)?;
    let params = Params {
        radius: Radius::Voxels(100.0),
        ..Params::default()
    };
    let resolved = params.resolve(field.spacing)?;
    let sweeper = Sweeper::with_walk(&field, &resolved, walk);
    let mut sums = Sums::new(field.dims);
    // A direction off every axis and diagonal, as most of a run's are.
    let omega = DVec3::new(0.31, 0.52, 0.79).normalize();
    for _ in 0..sweeps.parse::<usize>()? {
        sweeper.sweep(omega, &mut sums);
    }
    println!("{walk}: {sweeps} sweeps of {} voxels", volume.len());
    Ok(())
}
