//! Every WGSL kernel parses and validates with naga, and the Rust mirrors of the shared structs
//! have exactly naga's sizes and member offsets. No GPU needed: this runs everywhere.
#![cfg(feature = "gpu")]

use std::mem::{offset_of, size_of};

use naga::valid::{Capabilities, ValidationFlags, Validator};
use vicinity::gpu::layout::{shader_source, Globals, Kernel, SweepParams, TexelParams};
use vicinity::render::RenderParams;

fn module(kernel: Kernel, depth: u32, chunks: u32) -> naga::Module {
    let source = shader_source(kernel, depth, chunks);
    let module = naga::front::wgsl::parse_str(&source)
        .unwrap_or_else(|e| panic!("{kernel:?}: {}", e.emit_to_string(&source)));
    Validator::new(ValidationFlags::all(), Capabilities::default())
        .validate(&module)
        .unwrap_or_else(|e| panic!("{kernel:?}: {}", e.emit_to_string(&source)));
    module
}

#[test]
fn every_kernel_validates() {
    for (depth, chunks) in [(1, 1), (7, 3), (64, 9)] {
        module(Kernel::Sweep, depth, chunks);
        module(Kernel::Lockstep, depth, chunks);
    }
    module(Kernel::Finalize, 1, 0);
    module(Kernel::Texels, 1, 0);
    module(Kernel::Render, 1, 0);
    module(Kernel::Stream, 1, 0);
    module(Kernel::Merge, 1, 0);
}

/// One name per kernel: its one entry point is named as the kernel (and so as its file, its
/// pipeline label `vicinity.NAME`, its host module `gpu::NAME` and its CPU mirror `cpu::NAME`).
#[test]
fn each_kernel_has_one_entry_point_of_its_name() {
    for kernel in Kernel::ALL {
        let m = module(kernel, 4, 2);
        let names: Vec<&str> = m.entry_points.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, vec![kernel.name()], "{kernel:?}");
    }
}

/// The value of the WGSL constant `name` in `module`.
fn constant(module: &naga::Module, name: &str) -> naga::Literal {
    let (_, c) = module
        .constants
        .iter()
        .find(|(_, c)| c.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("no WGSL constant {name}"));
    match module.global_expressions[c.init] {
        naga::Expression::Literal(l) => l,
        ref other => panic!("{name} is {other:?}, not a literal"),
    }
}

/// The constants the kernels share with the host are the host's, read back from naga's module
/// of every kernel that uses them.
#[test]
fn shared_constants_match_the_host() {
    for kernel in Kernel::ALL {
        let m = module(kernel, 4, 2);
        assert_eq!(
            constant(&m, "FIXED_ONE"),
            naga::Literal::I32(vicinity::heuristic::ONE)
        );
        assert_eq!(
            constant(&m, "SKIP_NORMAL_ABOVE"),
            naga::Literal::F32(vicinity::field::SKIP_NORMAL_ABOVE)
        );
        assert_eq!(
            constant(&m, "OPAQUE"),
            naga::Literal::F32(vicinity::render::OPAQUE)
        );
    }
    // The trace sites are the host's list, in its order.
    let m = module(Kernel::Sweep, 4, 2);
    for (i, site) in vicinity::gpu::layout::Site::ALL.iter().enumerate() {
        let name = format!("SITE_{}", site.name());
        assert_eq!(constant(&m, &name), naga::Literal::U32(i as u32), "{name}");
    }
    assert_eq!(
        constant(&m, "TRACE_WORDS"),
        naga::Literal::U32(vicinity::gpu::layout::TRACE_WORDS as u32)
    );
    // The marker test separates SKIP_NORMAL from every unit normal.
    let skip = vicinity::field::SKIP_NORMAL[0];
    assert!(1.0 < vicinity::field::SKIP_NORMAL_ABOVE && vicinity::field::SKIP_NORMAL_ABOVE < skip);
}

/// (name, offset) of each Rust field, in declaration order.
macro_rules! fields {
    ($t:ty: $($f:ident),*) => { vec![$((stringify!($f), offset_of!($t, $f))),*] };
}

fn check_struct(module: &naga::Module, name: &str, size: usize, fields: Vec<(&str, usize)>) {
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(module.to_ctx()).unwrap();
    let (handle, ty) = module
        .types
        .iter()
        .find(|(_, t)| t.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("no WGSL struct {name}"));
    let naga::TypeInner::Struct { members, .. } = &ty.inner else {
        panic!("{name} is not a struct")
    };
    assert_eq!(layouter[handle].size as usize, size, "size of {name}");
    let wgsl: Vec<(&str, usize)> = members
        .iter()
        .map(|m| (m.name.as_deref().unwrap(), m.offset as usize))
        .collect();
    assert_eq!(wgsl, fields, "members of {name}");
}

#[test]
fn rust_structs_match_the_wgsl_layout() {
    let m = module(Kernel::Sweep, 4, 2);
    check_struct(
        &m,
        "Globals",
        size_of::<Globals>(),
        fields!(Globals: voxel_count, binary, heuristic, tangent_q, max_steps, fallback_threads, fallback_depth, chunk_voxels, lut_offset, loop_budget, floor),
    );
    check_struct(
        &m,
        "SweepParams",
        size_of::<SweepParams>(),
        fields!(SweepParams: omega_x, omega_y, omega_z, step, radius, reach, lag, axis, other0, other1, key_count0, key_count1, key_min0, key_min1, stride0, stride1, table_offset, n_a, range_offset0, range_offset1, line_count, sense, span_offset0, span_offset1, transposed),
    );
    let m = module(Kernel::Texels, 1, 0);
    check_struct(
        &m,
        "TexelParams",
        size_of::<TexelParams>(),
        fields!(TexelParams: nx, ny, nz, pitch_words, half, _pad0, _pad1, _pad2),
    );
    let m = module(Kernel::Render, 1, 0);
    check_struct(
        &m,
        "RenderParams",
        size_of::<RenderParams>(),
        fields!(RenderParams: width, height, mode, shading, nx, ny, nz, max_steps, spacing, extent, plane, right, up, forward, light, coeffs, background, surface),
    );
}
