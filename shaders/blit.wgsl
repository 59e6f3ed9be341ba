// `vicinity view`: copies the renderer's image (linear RGBA f32 per pixel, row 0 at the top, the
// output of `render.wgsl`) into the window's rectangle `origin`..`origin + size`. The window's
// surface is a non-sRGB 8-bit format, so a channel x is stored as round(255·x), the bytes of
// `vicinity render`'s PNG of the same view.

struct Blit {
    origin: vec2<u32>,
    size: vec2<u32>,
}

@group(0) @binding(0) var<uniform> B: Blit;
@group(0) @binding(1) var<storage, read> pixels: array<vec4<f32>>;

// One triangle covering the viewport; the viewport is the image's rectangle.
@vertex
fn vertex(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    let p = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u));
    return vec4<f32>(p * 2.0 - 1.0, 0.0, 1.0);
}

@fragment
fn fragment(@builtin(position) at: vec4<f32>) -> @location(0) vec4<f32> {
    let xy = min(vec2<u32>(at.xy) - B.origin, B.size - 1u);
    let c = pixels[xy.y * B.size.x + xy.x];
    return vec4<f32>(clamp(c.rgb, vec3<f32>(0.0), vec3<f32>(1.0)), 1.0);
}
