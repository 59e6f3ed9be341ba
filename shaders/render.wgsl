// One invocation per pixel: an orthographic ray through the volume, finding an isosurface or
// compositing through a transfer function, shaded with the light volume (§3.4). The CPU mirror
// is `src/cpu/render.rs` (same functions, same f32 operations in the same order); the module
// docs of `src/render/mod.rs` define what a ray does.
//
// No loop runs inside a sample: lavapipe ends an invocation's loops after 65 535 iterations in
// all, so the eight corners are written out and a ray takes at most `max_steps` samples.

@group(0) @binding(0) var<uniform> P: RenderParams;
@group(0) @binding(1) var<storage, read> values: array<f32>;
@group(0) @binding(2) var<storage, read> light: array<f32>;
@group(0) @binding(3) var<storage, read> table: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> pixels: array<vec4<f32>>;

fn index(i: u32, j: u32, k: u32) -> u32 {
    return i + P.nx * (j + P.ny * k);
}

fn value_at(i: u32, j: u32, k: u32) -> f32 {
    return values[index(i, j, k)];
}

// A sample position: the cell's lower corner and the fractions within it.
struct Cell {
    base: vec3<u32>,
    f: vec3<f32>,
}

fn cell(p: vec3<f32>) -> Cell {
    let n = vec3<f32>(f32(P.nx), f32(P.ny), f32(P.nz));
    let q = clamp(p / P.spacing.xyz, vec3<f32>(0.0), n - 1.0);
    let base = min(floor(q), n - 2.0);
    return Cell(vec3<u32>(base), q - base);
}

fn trilinear(c000: f32, c100: f32, c010: f32, c110: f32, c001: f32, c101: f32, c011: f32, c111: f32, f: vec3<f32>) -> f32 {
    let c00 = mix(c000, c100, f.x);
    let c10 = mix(c010, c110, f.x);
    let c01 = mix(c001, c101, f.x);
    let c11 = mix(c011, c111, f.x);
    return mix(mix(c00, c10, f.y), mix(c01, c11, f.y), f.z);
}

fn sample_value(p: vec3<f32>) -> f32 {
    let c = cell(p);
    let b = c.base;
    return trilinear(
        value_at(b.x, b.y, b.z), value_at(b.x + 1u, b.y, b.z),
        value_at(b.x, b.y + 1u, b.z), value_at(b.x + 1u, b.y + 1u, b.z),
        value_at(b.x, b.y, b.z + 1u), value_at(b.x + 1u, b.y, b.z + 1u),
        value_at(b.x, b.y + 1u, b.z + 1u), value_at(b.x + 1u, b.y + 1u, b.z + 1u),
        c.f);
}

// Ẽ at p from the cell's corners whose value is at least `threshold`, with their trilinear
// weights renormalised (every corner when none is): a corner below an isosurface measured its
// light against its own lower value, so the surface's own material occludes it.
fn light_corner(i: u32, j: u32, k: u32, w: f32, threshold: f32, acc: vec2<f32>) -> vec2<f32> {
    let n = index(i, j, k);
    if values[n] >= threshold {
        return acc + vec2<f32>(w * light[n], w);
    }
    return acc;
}

fn sample_light(p: vec3<f32>, threshold: f32) -> f32 {
    let c = cell(p);
    let b = c.base;
    let f = c.f;
    let g = 1.0 - f;
    var acc = vec2<f32>(0.0);
    acc = light_corner(b.x, b.y, b.z, g.x * g.y * g.z, threshold, acc);
    acc = light_corner(b.x + 1u, b.y, b.z, f.x * g.y * g.z, threshold, acc);
    acc = light_corner(b.x, b.y + 1u, b.z, g.x * f.y * g.z, threshold, acc);
    acc = light_corner(b.x + 1u, b.y + 1u, b.z, f.x * f.y * g.z, threshold, acc);
    acc = light_corner(b.x, b.y, b.z + 1u, g.x * g.y * f.z, threshold, acc);
    acc = light_corner(b.x + 1u, b.y, b.z + 1u, f.x * g.y * f.z, threshold, acc);
    acc = light_corner(b.x, b.y + 1u, b.z + 1u, g.x * f.y * f.z, threshold, acc);
    acc = light_corner(b.x + 1u, b.y + 1u, b.z + 1u, f.x * f.y * f.z, threshold, acc);
    if acc.y > 0.0 {
        return acc.x / acc.y;
    }
    return trilinear(
        light[index(b.x, b.y, b.z)], light[index(b.x + 1u, b.y, b.z)],
        light[index(b.x, b.y + 1u, b.z)], light[index(b.x + 1u, b.y + 1u, b.z)],
        light[index(b.x, b.y, b.z + 1u)], light[index(b.x + 1u, b.y, b.z + 1u)],
        light[index(b.x, b.y + 1u, b.z + 1u)], light[index(b.x + 1u, b.y + 1u, b.z + 1u)],
        f);
}

// SPEC "Normals": central differences in physical units, one-sided at a border.
fn gradient_at(i: u32, j: u32, k: u32) -> vec3<f32> {
    let x0 = select(i - 1u, 0u, i == 0u);
    let x1 = min(i + 1u, P.nx - 1u);
    let y0 = select(j - 1u, 0u, j == 0u);
    let y1 = min(j + 1u, P.ny - 1u);
    let z0 = select(k - 1u, 0u, k == 0u);
    let z1 = min(k + 1u, P.nz - 1u);
    return vec3<f32>(
        (value_at(x1, j, k) - value_at(x0, j, k)) / (f32(x1 - x0) * P.spacing.x),
        (value_at(i, y1, k) - value_at(i, y0, k)) / (f32(y1 - y0) * P.spacing.y),
        (value_at(i, j, z1) - value_at(i, j, z0)) / (f32(z1 - z0) * P.spacing.z));
}

fn sample_gradient(p: vec3<f32>) -> vec3<f32> {
    let c = cell(p);
    let b = c.base;
    let f = c.f;
    let g00 = mix(gradient_at(b.x, b.y, b.z), gradient_at(b.x + 1u, b.y, b.z), f.x);
    let g10 = mix(gradient_at(b.x, b.y + 1u, b.z), gradient_at(b.x + 1u, b.y + 1u, b.z), f.x);
    let g01 = mix(gradient_at(b.x, b.y, b.z + 1u), gradient_at(b.x + 1u, b.y, b.z + 1u), f.x);
    let g11 = mix(gradient_at(b.x, b.y + 1u, b.z + 1u), gradient_at(b.x + 1u, b.y + 1u, b.z + 1u), f.x);
    return mix(mix(g00, g10, f.y), mix(g01, g11, f.y), f.z);
}

// I at p for a ray going along `dir`; Ẽ from the corners at or above `threshold`.
fn shade(p: vec3<f32>, dir: vec3<f32>, threshold: f32) -> f32 {
    let view = -dir;
    let g = sample_gradient(p);
    // Scale before squaring, so that no gradient underflows or overflows.
    let m = max(abs(g.x), max(abs(g.y), abs(g.z)));
    var n = view;
    if m > 0.0 {
        let s = g / m;
        n = -s / sqrt(dot(s, s));
    }
    if dot(n, view) < 0.0 {
        n = -n;
    }
    let l = P.light.xyz;
    let h = normalize(l + view);
    let nl = max(dot(n, l), 0.0);
    var spec = 0.0;
    if nl > 0.0 {
        spec = pow(max(dot(n, h), 0.0), P.light.w);
    }
    let kd = P.coeffs.y * nl;
    let ks = P.coeffs.z * spec;
    switch P.shading {
        case 0u: {
            return min(kd + ks, 1.0);
        }
        case 1u: {
            return sample_light(p, threshold);
        }
        case 2u: {
            let e = sample_light(p, threshold);
            return min(e * kd + pow(e, P.light.w) * ks, 1.0);
        }
        default: {
            let e = sample_light(p, threshold);
            return min(P.coeffs.x * e + kd + ks, 1.0);
        }
    }
}

// The ray's parameter range inside the box of voxel centres (empty: t.x > t.y).
fn slab(origin: vec3<f32>, dir: vec3<f32>) -> vec2<f32> {
    var t0 = 0.0;
    var t1 = P.plane.w;
    for (var a = 0u; a < 3u; a++) {
        let o = origin[a];
        let d = dir[a];
        let e = P.extent[a];
        if abs(d) < 1e-12 {
            if o < 0.0 || o > e {
                return vec2<f32>(1.0, 0.0);
            }
        } else {
            let ta = (0.0 - o) / d;
            let tb = (e - o) / d;
            t0 = max(t0, min(ta, tb));
            t1 = min(t1, max(ta, tb));
        }
    }
    return vec2<f32>(t0, t1);
}

fn lookup(v: f32) -> vec4<f32> {
    let x = clamp(v, 0.0, 1.0) * f32(arrayLength(&table) - 1u);
    let i = min(u32(x), arrayLength(&table) - 1u);
    let j = min(i + 1u, arrayLength(&table) - 1u);
    return mix(table[i], table[j], x - f32(i));
}

fn trace(px: u32, py: u32) -> vec4<f32> {
    let sx = 2.0 * (f32(px) + 0.5) / f32(P.width) - 1.0;
    let sy = 1.0 - 2.0 * (f32(py) + 0.5) / f32(P.height);
    let origin = P.plane.xyz + sx * P.right.xyz + sy * P.up.xyz;
    let dir = P.forward.xyz;
    let background = vec4<f32>(P.background.xyz, 1.0);
    let t = slab(origin, dir);
    if t.x > t.y {
        return background;
    }
    let h = P.spacing.w;
    let steps = min(u32(ceil((t.y - t.x) / h)), P.max_steps);
    if P.mode == 0u {
        let iso = P.forward.w;
        var prev = sample_value(origin + t.x * dir) - iso;
        for (var i = 1u; i <= steps; i++) {
            let ti = min(t.x + f32(i) * h, t.y);
            let cur = sample_value(origin + ti * dir) - iso;
            if prev < 0.0 && cur >= 0.0 {
                var lo = min(t.x + f32(i - 1u) * h, t.y);
                var hi = ti;
                for (var r = 0u; r < u32(P.coeffs.w); r++) {
                    let mid = 0.5 * (lo + hi);
                    if sample_value(origin + mid * dir) - iso >= 0.0 {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                let intensity = shade(origin + hi * dir, dir, iso);
                return vec4<f32>(P.surface.xyz * intensity, 1.0);
            }
            prev = cur;
        }
        return background;
    }
    var colour = vec3<f32>(0.0);
    var alpha = 0.0;
    let exponent = h / P.extent.w;
    for (var i = 0u; i <= steps; i++) {
        let p = origin + min(t.x + f32(i) * h, t.y) * dir;
        let s = lookup(sample_value(p));
        if s.w > 0.0 {
            let a = 1.0 - pow(1.0 - min(s.w, 1.0), exponent);
            let c = s.xyz * shade(p, dir, -1.0);
            colour += (1.0 - alpha) * a * c;
            alpha += (1.0 - alpha) * a;
            if alpha >= OPAQUE {
                break;
            }
        }
    }
    return vec4<f32>(colour + (1.0 - alpha) * P.background.xyz, 1.0);
}


@compute @workgroup_size(8, 8)
fn render(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= P.width || id.y >= P.height {
        return;
    }
    pixels[id.x + P.width * id.y] = trace(id.x, id.y);
}
