// Philox4x32-10 (Salmon et al., "Parallel random numbers: as easy as 1, 2, 3", SC'11) and the
// integer-only Box-Muller transform shared by every kernel that draws random numbers.
//
// Library: functions only, no bindings; prepended to the kernels that use it. The CPU twin is
// `kernels/src/philox.rs`. Everything here is integer arithmetic plus exactly-rounded f32
// conversions and one f32 multiply, so results are bit-identical on every device and the CPU.

const PHILOX_M0: u32 = 0xD2511F53u;
const PHILOX_M1: u32 = 0xCD9E8D57u;
const PHILOX_W0: u32 = 0x9E3779B9u;
const PHILOX_W1: u32 = 0xBB67AE85u;

// atan(2^-i) in binary-angle units (2^32 = one turn), i = 0..29.
const CORDIC_ATAN = array<i32, 30>(
    536870912, 316933406, 167458907, 85004756, 42667331, 21354465, 10679838, 5340245, 2670163,
    1335087, 667544, 333772, 166886, 83443, 41722, 20861, 10430, 5215, 2608, 1304, 652, 326, 163,
    81, 41, 20, 10, 5, 3, 1);
// prod_i 1/sqrt(1 + 2^-2i) in Q1.30: CORDIC's gain, applied up front.
const CORDIC_K_Q30: i32 = 652032874;
// 2 ln 2 in Q2.30.
const TWO_LN2_Q30: u32 = 1488522236u;
const TWO_POW_M24: f32 = 5.9604644775390625e-8;
const TWO_POW_M59: f32 = 1.7347234759768071e-18;

// Full 64-bit product of two u32 as (hi, lo), from 16-bit halves (WGSL has no u64).
fn mul_wide(a: u32, b: u32) -> vec2<u32> {
    let a0 = a & 0xFFFFu;
    let a1 = a >> 16u;
    let b0 = b & 0xFFFFu;
    let b1 = b >> 16u;
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let p10 = a1 * b0;
    let p11 = a1 * b1;
    let mid = (p00 >> 16u) + (p01 & 0xFFFFu) + (p10 & 0xFFFFu);
    let hi = p11 + (p01 >> 16u) + (p10 >> 16u) + (mid >> 16u);
    return vec2<u32>(hi, a * b);
}

fn philox4x32_10(counter: vec4<u32>, key: vec2<u32>) -> vec4<u32> {
    var c = counter;
    var k = key;
    for (var round = 0u; round < 10u; round++) {
        let p0 = mul_wide(PHILOX_M0, c.x);
        let p1 = mul_wide(PHILOX_M1, c.z);
        c = vec4<u32>(p1.x ^ c.y ^ k.x, p1.y, p0.x ^ c.w ^ k.y, p0.y);
        k = vec2<u32>(k.x + PHILOX_W0, k.y + PHILOX_W1);
    }
    return c;
}

// Four random words for draw `index` of (seed, stream, counter); see `philox::draw`.
fn philox_draw(key: vec2<u32>, stream: u32, counter: vec2<u32>, index: u32) -> vec4<u32> {
    return philox4x32_10(vec4<u32>(index, counter.x, counter.y, stream), key);
}

// Uniform on (0, 1): odd multiples of 2^-24, exact in f32.
fn uniform_from_bits(x: u32) -> f32 {
    return f32((x >> 8u) | 1u) * TWO_POW_M24;
}

// -log2((a | 1) / 2^32) in Q6.26 by the squaring method (26 fraction bits).
fn neg_log2_q26(a: u32) -> u32 {
    let x = a | 1u;
    let lz = countLeadingZeros(x);
    var m = x << lz;
    var f = 0u;
    for (var i = 0u; i < 26u; i++) {
        let sq = mul_wide(m, m);
        f = f << 1u;
        if (sq.x >> 31u) != 0u {
            f = f | 1u;
            m = sq.x;
        } else {
            m = (sq.x << 1u) | (sq.y >> 31u);
        }
    }
    return ((1u + lz) << 26u) - f;
}

// floor(sqrt(hi * 2^32)), digit by digit; the remainder needs 35 bits, kept as (rh, rl).
fn isqrt_hi(hi: u32) -> u32 {
    var rh = 0u;
    var rl = 0u;
    var root = 0u;
    for (var i = 31i; i >= 0i; i--) {
        var bits = 0u;
        if i >= 16i {
            bits = (hi >> (2u * u32(i - 16i))) & 3u;
        }
        rh = (rh << 2u) | (rl >> 30u);
        rl = (rl << 2u) | bits;
        root = root << 1u;
        let th = root >> 31u;
        let tl = (root << 1u) | 1u;
        if rh > th || (rh == th && rl >= tl) {
            let borrow = select(0u, 1u, rl < tl);
            rl = rl - tl;
            rh = rh - th - borrow;
            root = root | 1u;
        }
    }
    return root;
}

// (cos, sin) of 2*pi*b/2^32 in Q1.30 by 30 CORDIC rotations after quadrant reduction.
fn cordic_cos_sin(b: u32) -> vec2<i32> {
    let quadrant = b >> 30u;
    var z = i32(b & 0x3FFFFFFFu);
    var x = CORDIC_K_Q30;
    var y = 0i;
    for (var i = 0u; i < 30u; i++) {
        let dx = y >> i;
        let dy = x >> i;
        if z >= 0i {
            x = x - dx;
            y = y + dy;
            z = z - CORDIC_ATAN[i];
        } else {
            x = x + dx;
            y = y - dy;
            z = z + CORDIC_ATAN[i];
        }
    }
    switch quadrant {
        case 0u: { return vec2<i32>(x, y); }
        case 1u: { return vec2<i32>(-y, x); }
        case 2u: { return vec2<i32>(-x, -y); }
        default: { return vec2<i32>(y, -x); }
    }
}

// x truncated to its 24 leading significant bits, so that the conversion to f32 is exact.
fn exact_f32(x: u32) -> f32 {
    let lz = countLeadingZeros(x);
    var keep = x;
    if lz < 8u {
        keep = x & ~((1u << (8u - lz)) - 1u);
    }
    return f32(keep);
}

// r * c * 2^-59 for r in Q3.29 and c in Q1.30: one rounding (the multiply).
fn fixed_product(r: u32, c: i32) -> f32 {
    let v = exact_f32(r) * exact_f32(u32(abs(c))) * TWO_POW_M59;
    return select(v, -v, c < 0i);
}

// Two independent standard normals from two random words (Box-Muller in fixed point).
fn box_muller(a: u32, b: u32) -> vec2<f32> {
    let l = neg_log2_q26(a);
    let p = mul_wide(l, TWO_LN2_Q30);
    let r2 = (p.x << 2u) | (p.y >> 30u);
    let r = isqrt_hi(r2);
    let cs = cordic_cos_sin(b);
    return vec2<f32>(fixed_product(r, cs.x), fixed_product(r, cs.y));
}
