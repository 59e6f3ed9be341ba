// vicinity.texels: copies Ẽ into rows padded to 256 bytes, as R32Float or packed R16Float, so
// copy_buffer_to_texture can fill a 3D texture without a round trip through host memory.
// One invocation per output word.

@group(0) @binding(0) var<uniform> t: TexelParams;
@group(0) @binding(1) var<storage, read> light: array<f32>;
@group(0) @binding(2) var<storage, read_write> packed: array<u32>;

// IEEE binary16 bits of x, rounded to nearest even (pack2x16float needs a capability that not
// every adapter has; Ẽ is finite and non-negative, so no NaN or infinity handling is needed
// beyond saturation).
fn f16_bits(x: f32) -> u32 {
    let b = bitcast<u32>(x);
    let sign = (b >> 16u) & 0x8000u;
    let e = i32((b >> 23u) & 0xFFu) - 112;
    var m = b & 0x7FFFFFu;
    if e >= 31 {
        return sign | 0x7C00u;
    }
    if e <= 0 {
        if e < -10 {
            return sign;
        }
        m = m | 0x800000u;
        let shift = u32(14 - e);
        var h = m >> shift;
        let rem = m & ((1u << shift) - 1u);
        let half = 1u << (shift - 1u);
        if rem > half || (rem == half && (h & 1u) == 1u) {
            h += 1u;
        }
        return sign | h;
    }
    var h = (u32(e) << 10u) | (m >> 13u);
    let rem = m & 0x1FFFu;
    if rem > 0x1000u || (rem == 0x1000u && (h & 1u) == 1u) {
        h += 1u;
    }
    return sign | h;
}

@compute @workgroup_size(64)
fn texels(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let w = gid.y * groups.x * 64u + gid.x;
    let rows = t.ny * t.nz;
    if w >= t.pitch_words * rows {
        return;
    }
    let row = w / t.pitch_words;
    let col = w % t.pitch_words;
    let base = row * t.nx;
    if t.half == 1u {
        let x = 2u * col;
        var word = 0u;
        if x < t.nx {
            word = f16_bits(light[base + x]);
        }
        if x + 1u < t.nx {
            word = word | (f16_bits(light[base + x + 1u]) << 16u);
        }
        packed[w] = word;
    } else {
        packed[w] = select(0u, bitcast<u32>(light[base + min(col, t.nx - 1u)]), col < t.nx);
    }
}
