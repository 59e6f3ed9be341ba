//! A renderer's use of the light volume, end to end: compute Ẽ for the bone of the built-in CT
//! head (only the voxels that surface needs), then render the paper's three panels with the
//! library's renderer and write them as one PNG.
//!
//! `cargo run --release --example render_figure -- [OUT.png]`

use std::path::Path;

use vicinity::render::{figure, Mode, RenderOptions, Scene, Shading, View};
use vicinity::{Backend, Engine, Needed, Params};

fn main() -> Result<(), vicinity::Error> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "bone.png".into());
    let volume = vicinity::io::read(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/data/headsq.nrrd"
    )))?;
    let iso = 1150.0;
    let params = Params {
        needed: Needed::Values(vec![[iso, iso]]),
        ..Params::default()
    };
    // One engine computes and renders (a hardware GPU when there is one, else the CPU).
    let engine = Engine::new(Backend::Auto)?;
    let light = engine.compute(&volume, &params)?;
    let scene = Scene::new(&volume, Some(&light.values))?;
    let mut panels = Vec::new();
    for shading in [Shading::Vicinity, Shading::Phong, Shading::Modulated] {
        let options = RenderOptions {
            mode: Mode::Iso(iso),
            shading,
            // headsq's z axis runs from the crown down: turn the image upright.
            view: View {
                roll: 180.0,
                zoom: 1.3,
                ..View::default()
            },
            ..RenderOptions::default()
        };
        let image = engine.render(&scene, &options)?;
        eprintln!("{shading:?}: drawn on the {}", engine.backend());
        panels.push((shading.label().to_string(), image));
    }
    figure::write_png(Path::new(&out), &figure::compose(&panels))?;
    println!("{out}");
    Ok(())
}
