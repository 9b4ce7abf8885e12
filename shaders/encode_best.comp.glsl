#version 450
#extension GL_GOOGLE_include_directive : require
// Best mode's code search, one block a thread (fiblet-codec's offload module prepares the jobs,
// with each block's first cap, and checks the results): fiblet_codec's `choose_codes` (caps
// from the first one down `cap_search`, then wider while a code clamps), each cap a greedy run
// or a beam search over the 7 nearest sunflower codes, then the sequential decode of the codes
// kept. Operation for operation the CPU encoder's: f32 chains without fused multiply-adds
// (every variable on the way is `precise`; the SPIR-V test checks it), f64 code choice from
// +, −, ×, ÷, √, truncation and tables only (the compander power is `map::pow_unit`, its table
// read from the codec), costs ordered as Rust's `total_cmp`.

layout(local_size_x = 64) in;

#define MAX_BEAM 8
#define MAX_POINTS 124
#define MAX_CANDIDATES 8
#define GRID 32
#define CELL_CODES 16

layout(std430, binding = 2) readonly buffer Luts { float luts[]; };
layout(std430, binding = 6) readonly buffer Ratios { double ratios[]; };
layout(std430, binding = 7) readonly buffer SearchCodes { uint search_codes[]; };
layout(std430, binding = 8) readonly buffer SearchX { double search_x[]; };
layout(std430, binding = 9) readonly buffer SearchY { double search_y[]; };
// map::PowTable: 1/cⱼ, ln cⱼ, 2^(j/64), the ln and exp series, ln2/64, 64/ln2
layout(std430, binding = 10) readonly buffer Power { double power[]; };

layout(push_constant) uniform Params {
    double disk_exponent;   // 0.5 / γ
    uint block_count;
    uint block_words;
    float origin_x;
    float origin_y;
    float origin_z;
    float scale;
    uint ncaps;
    uint beam_width;
    uint cap_search;
    uint flags;             // 1: per-fiblet caps, 2: no compander (γ = 1)
    uint candidates;        // nearest codes a beam extends each sequence with
} pc;

#include "encode_common.glsl"

const uint PER_FIBLET_CAPS = 1u;
const uint NO_COMPANDER = 2u;

// the block being encoded
uint first_point;
uint count;
float step;
vec3 p1;
double infinity;

uint codes[MAX_POINTS];
uint best_codes[MAX_POINTS];

// beams and their candidates
float beam_g[MAX_BEAM * 9];
vec3 beam_o[MAX_BEAM];
double beam_cost[MAX_BEAM];
double beam_max[MAX_BEAM];
float next_g[MAX_BEAM * 9];
double cand_cost[MAX_BEAM];
double cand_max[MAX_BEAM];
uint cand_parent[MAX_BEAM];
uint cand_code[MAX_BEAM];
uint cand_clamped[MAX_BEAM];
vec3 cand_o[MAX_BEAM];
// per step and beam: parent | code << 3 | clamped << 11, two 16-bit entries a word
uint history[(MAX_POINTS - 2) * MAX_BEAM / 2];

dvec3 target_at(uint j) {
    return target_of(point_at(first_point + j));
}

// f64::max: the other one when one is NaN
double dmax(double a, double b) {
    if (isnan(a)) {
        return b;
    }
    if (isnan(b)) {
        return a;
    }
    return b > a ? b : a;
}

double score(double sum, double mx) {
    precise double s = sum / double(max(count, 1u)) + mx;
    return s;
}

// f64::total_cmp(a, b) < 0
bool total_less(double a, double b) {
    uvec2 x = unpackDouble2x32(a);
    uvec2 y = unpackDouble2x32(b);
    if ((x.y & 0x80000000u) != 0u) {
        x = uvec2(~x.x, x.y ^ 0x7fffffffu);
    }
    if ((y.y & 0x80000000u) != 0u) {
        y = uvec2(~y.x, y.y ^ 0x7fffffffu);
    }
    int hx = int(x.y);
    int hy = int(y.y);
    return hx < hy || (hx == hy && x.x < y.x);
}

// map::PowTable's layout
const uint POW_INV_C = 0u;
const uint POW_LN_C = 64u;
const uint POW_EXP2 = 128u;
const uint POW_LN_SERIES = 192u;
const uint POW_EXP_SERIES = 199u;
const uint POW_LN2_64 = 206u;
const uint POW_INV_LN2_64 = 207u;

// map::estrin7: Σ power[base + i]·xⁱ, i < 7, in the same tree
double estrin7(uint base, double x) {
    precise double x2 = x * x;
    precise double x4 = x2 * x2;
    precise double b0 = power[base] + power[base + 1u] * x;
    precise double b1 = power[base + 2u] + power[base + 3u] * x;
    precise double b2 = power[base + 4u] + power[base + 5u] * x;
    precise double r = (b0 + b1 * x2) + (b2 + power[base + 6u] * x2) * x4;
    return r;
}

// map::pow_unit: tᵉ for t in [0, 1], e in (0, 1]
double pow_unit(double t, double e) {
    if (isnan(t)) {
        return t;
    }
    if (t < 1e-300lf) {
        return 0.0lf;
    }
    if (t >= 1.0lf) {
        return 1.0lf;
    }
    uvec2 bits = unpackDouble2x32(t);
    int k = int((bits.y >> 20) & 0x7ffu) - 1023;
    precise double m = packDouble2x32(uvec2(bits.x, (bits.y & 0x000fffffu) | 0x3ff00000u));
    uint j = (bits.y >> 14) & 63u;
    precise double u = m * power[POW_INV_C + j] - 1.0lf;
    precise double ln_t = double(k) * (power[POW_LN2_64] * 64.0lf)
        + (power[POW_LN_C + j] + u * estrin7(POW_LN_SERIES, u));
    precise double y = e * ln_t;
    // ⌊v⌋ as the CPU's truncation then adjustment (v in [−64000, 1])
    precise double v = y * power[POW_INV_LN2_64] + 0.5lf;
    precise double q = double(int(v));
    if (q > v) {
        q = q - 1.0lf;
    }
    precise double r = y - q * power[POW_LN2_64];
    int qi = int(q);
    int n = qi >> 6;
    uint i = uint(qi & 63);
    precise double result = estrin7(POW_EXP_SERIES, r) * power[POW_EXP2 + i]
        * packDouble2x32(uvec2(0u, uint(n + 1023) << 20));
    return result;
}

// map::sunflower_disk_raw with map::disk_at: the disk point (x, y) of the local direction l and
// whether it lay beyond the cap
dvec3 sunflower_disk(dvec3 l, double ratio) {
    precise double p2 = l.y * l.y + l.z * l.z;
    precise double n2 = l.x * l.x + p2;
    if (isnan(n2) || n2 <= 0.0lf) {
        return dvec3(0.0lf);
    }
    precise double n = sqrt(n2);
    precise double t;
    if (l.x > 0.0lf) {
        t = p2 / (n * (n + l.x) * ratio);
    } else {
        t = (1.0lf - l.x / n) / ratio;
    }
    bool clamped = t > 1.0lf;
    if (clamped) {
        t = 1.0lf;
    }
    if (p2 == 0.0lf) {
        return l.x >= 0.0lf ? dvec3(0.0lf) : dvec3(1.0lf, 0.0lf, clamped ? 1.0lf : 0.0lf);
    }
    precise double r;
    if ((pc.flags & NO_COMPANDER) != 0u) {
        r = sqrt(t);
    } else {
        r = pow_unit(t, pc.disk_exponent);
    }
    precise double k = r / sqrt(p2);
    precise double x = k * l.y;
    precise double y = k * l.z;
    return dvec3(x, y, clamped ? 1.0lf : 0.0lf);
}

// the grid cell of a disk coordinate, as the CPU's saturating cast then clamp
uint grid_cell(double v) {
    precise double c = (v + 1.0lf) * 0.5lf * double(GRID);
    if (!(c >= 0.0lf)) {
        return 0u;
    }
    return c >= double(GRID - 1) ? uint(GRID - 1) : uint(c);
}

bool key_less(uvec2 a, uvec2 b) {
    return a.y < b.y || (a.y == b.y && a.x < b.x);
}

uint nearest_out[MAX_CANDIDATES];

// SunflowerSearch::nearest: the n codes nearest to (x, y) among the cell's, nearest first
uint nearest(double x, double y, uint n) {
    uint cell = grid_cell(y) * uint(GRID) + grid_cell(x);
    uvec2 dk[CELL_CODES];
    uint dc[CELL_CODES];
    for (uint k = 0u; k < n; k++) {
        dk[k] = uvec2(0xffffffffu);
    }
    for (uint k = 0u; k < uint(CELL_CODES); k++) {
        uint code = (search_codes[cell * 4u + k / 4u] >> (8u * (k % 4u))) & 0xffu;
        precise double dx = search_x[cell * uint(CELL_CODES) + k] - x;
        precise double dy = search_y[cell * uint(CELL_CODES) + k] - y;
        precise double d = dx * dx + dy * dy;
        uvec2 e = unpackDouble2x32(d);
        uint i;
        if (k < n) {
            i = k;
        } else {
            if (!key_less(e, dk[n - 1u])) {
                continue;
            }
            i = n - 1u;
        }
        while (i > 0u && key_less(e, dk[i - 1u])) {
            dk[i] = dk[i - 1u];
            dc[i] = dc[i - 1u];
            i--;
        }
        dk[i] = e;
        dc[i] = code;
    }
    for (uint k = 0u; k < n; k++) {
        nearest_out[k] = dc[k];
    }
    return n;
}


// A ← A·R[code], the code's rotation read from the caps' table
void matmul_into(inout float a[9], uint lut_base) {
    MATMUL_INTO(a, luts, lut_base);
}

// `greedy`: one code a point, the nearest; returns (clamped, score) with score ∞ once it
// cannot beat `bound`
dvec2 run_greedy(uint cap, float g1[9], double bound) {
    float g[9] = g1;
    precise vec3 o = vec3(0.0);
    uint clamped = 0u;
    precise double sum = 0.0lf;
    double mx = 0.0lf;
    double ratio = ratios[cap];
    for (uint j = 2u; j < count; j++) {
        precise vec3 cur = p1 + o;
        dvec3 t = target_at(j);
        dvec3 l = local_target_of(g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7], g[8], cur, t);
        dvec3 disk = sunflower_disk(l, ratio);
        nearest(disk.x, disk.y, 1u);
        uint code = nearest_out[0];
        clamped += disk.z != 0.0lf ? 1u : 0u;
        codes[j] = code;
        matmul_into(g, (cap * 256u + code) * 9u);
        o = o + step * vec3(g[0], g[3], g[6]);
        precise vec3 p = p1 + o;
        precise dvec3 e = dvec3(p) - t;
        precise double e2 = e.x * e.x + e.y * e.y + e.z * e.z;
        sum = sum + e2;
        mx = dmax(mx, e2);
        if (bound < infinity && score(sum, mx) >= bound) {
            return dvec2(double(clamped), infinity);
        }
    }
    return dvec2(double(clamped), score(sum, mx));
}

bool cand_less(double cost, uint parent, uint code, uint i) {
    if (total_less(cost, cand_cost[i])) {
        return true;
    }
    if (total_less(cand_cost[i], cost)) {
        return false;
    }
    return parent < cand_parent[i] || (parent == cand_parent[i] && code < cand_code[i]);
}

void set_history(uint e, uint v) {
    uint w = e >> 1u;
    uint sh = (e & 1u) * 16u;
    history[w] = (history[w] & ~(0xffffu << sh)) | (v << sh);
}

uint get_history(uint e) {
    return (history[e >> 1u] >> ((e & 1u) * 16u)) & 0xffffu;
}

// `beam`: the `beam_width` best partial sequences, each extended by its nearest codes
dvec2 run_beam(uint cap, float g1[9], double bound) {
    uint k = pc.beam_width;
    for (uint i = 0u; i < 9u; i++) {
        beam_g[i] = g1[i];
    }
    beam_o[0] = vec3(0.0);
    beam_cost[0] = 0.0lf;
    beam_max[0] = 0.0lf;
    uint nb = 1u;
    double ratio = ratios[cap];
    for (uint j = 2u; j < count; j++) {
        uint nc = 0u;
        dvec3 t = target_at(j);
        for (uint bi = 0u; bi < nb; bi++) {
            uint gb = bi * 9u;
            precise vec3 cur = p1 + beam_o[bi];
            dvec3 l = local_target_of(beam_g[gb], beam_g[gb + 1u], beam_g[gb + 2u],
                                      beam_g[gb + 3u], beam_g[gb + 4u], beam_g[gb + 5u],
                                      beam_g[gb + 6u], beam_g[gb + 7u], beam_g[gb + 8u], cur, t);
            dvec3 disk = sunflower_disk(l, ratio);
            uint clamped = disk.z != 0.0lf ? 1u : 0u;
            uint n = nearest(disk.x, disk.y, pc.candidates);
            for (uint ci = 0u; ci < n; ci++) {
                uint code = nearest_out[ci];
                uint lb = (cap * 256u + code) * 9u;
                precise vec3 col;
                for (uint r = 0u; r < 3u; r++) {
                    col[r] = beam_g[gb + 3u * r] * luts[lb] + beam_g[gb + 3u * r + 1u] * luts[lb + 3u]
                        + beam_g[gb + 3u * r + 2u] * luts[lb + 6u];
                }
                precise vec3 o = beam_o[bi] + step * col;
                precise vec3 p = p1 + o;
                precise dvec3 e = dvec3(p) - t;
                precise double e2 = e.x * e.x + e.y * e.y + e.z * e.z;
                precise double cost = beam_cost[bi] + e2;
                double mx = dmax(beam_max[bi], e2);
                if (nc == k) {
                    if (!cand_less(cost, bi, code, k - 1u)) {
                        continue;
                    }
                    nc--;
                }
                uint i = nc;
                while (i > 0u && cand_less(cost, bi, code, i - 1u)) {
                    cand_cost[i] = cand_cost[i - 1u];
                    cand_max[i] = cand_max[i - 1u];
                    cand_parent[i] = cand_parent[i - 1u];
                    cand_code[i] = cand_code[i - 1u];
                    cand_clamped[i] = cand_clamped[i - 1u];
                    cand_o[i] = cand_o[i - 1u];
                    i--;
                }
                cand_cost[i] = cost;
                cand_max[i] = mx;
                cand_parent[i] = bi;
                cand_code[i] = code;
                cand_clamped[i] = clamped;
                cand_o[i] = o;
                nc++;
            }
        }
        for (uint i = 0u; i < nc; i++) {
            float g[9];
            uint pb = cand_parent[i] * 9u;
            for (uint q = 0u; q < 9u; q++) {
                g[q] = beam_g[pb + q];
            }
            matmul_into(g, (cap * 256u + cand_code[i]) * 9u);
            for (uint q = 0u; q < 9u; q++) {
                next_g[i * 9u + q] = g[q];
            }
            set_history((j - 2u) * k + i,
                        cand_parent[i] | cand_code[i] << 3u | cand_clamped[i] << 11u);
        }
        for (uint i = 0u; i < nc * 9u; i++) {
            beam_g[i] = next_g[i];
        }
        bool all_above = true;
        for (uint i = 0u; i < nc; i++) {
            beam_o[i] = cand_o[i];
            beam_cost[i] = cand_cost[i];
            beam_max[i] = cand_max[i];
            all_above = all_above && score(cand_cost[i], cand_max[i]) >= bound;
        }
        nb = nc;
        if (bound < infinity && all_above) {
            return dvec2(0.0lf, infinity);
        }
    }
    uint idx = 0u;
    uint clamped = 0u;
    for (uint j = count - 1u; j >= 2u; j--) {
        uint h = get_history((j - 2u) * k + idx);
        codes[j] = (h >> 3u) & 0xffu;
        clamped += (h >> 11u) & 1u;
        idx = h & 7u;
    }
    return dvec2(double(clamped), score(beam_cost[0], beam_max[0]));
}

dvec2 run_cap(uint cap, float g1[9], double bound) {
    return pc.beam_width <= 1u ? run_greedy(cap, g1, bound) : run_beam(cap, g1, bound);
}

bool have_best;
double best_score;
uint best_clamped;
uint best_cap;

uint try_cap(uint cap, float g1[9], bool may_stop) {
    double bound = have_best && may_stop ? best_score : infinity;
    dvec2 r = run_cap(cap, g1, bound);
    if (!have_best || r.y < best_score) {
        have_best = true;
        best_score = r.y;
        best_clamped = uint(r.x);
        best_cap = cap;
        for (uint j = 2u; j < count; j++) {
            best_codes[j] = codes[j];
        }
    }
    return uint(r.x);
}

void main() {
    uint b = block_index();
    if (b >= pc.block_count) {
        return;
    }
    infinity = packDouble2x32(uvec2(0u, 0x7ff00000u));
    Job job = load_job(b);
    first_point = job.first_point;
    count = job.count;
    step = job.step;
    p1 = job.p1;
    uint cap = job.cap;

    uint chosen = cap;
    uint clamped = 0u;
    if (count >= 3u) {
        bool per_fiblet = (pc.flags & PER_FIBLET_CAPS) != 0u;
        uint lo = per_fiblet ? cap - min(cap, pc.cap_search) : cap;
        have_best = false;
        uint last_clamped = 0u;
        for (uint c = lo; c <= cap; c++) {
            bool clamp_unused = c < cap || pc.cap_search >= 1u || !per_fiblet || cap + 1u >= pc.ncaps;
            last_clamped = try_cap(c, job.frame, clamp_unused);
        }
        uint c = cap;
        uint wider = 0u;
        while (per_fiblet && (last_clamped > 0u || wider < pc.cap_search) && c + 1u < pc.ncaps) {
            wider++;
            c++;
            last_clamped = try_cap(c, job.frame, false);
        }
        chosen = best_cap;
        clamped = best_clamped;
    }

    // the sequential decode of the codes kept, and its errors
    begin_block_words(b, jobs[b * JOB_WORDS + 4u] | chosen << 8u);
    bool outside = false;
    float g[9] = job.frame;
    precise vec3 o = vec3(0.0);
    for (uint j = 0u; j < count; j++) {
        vec3 p = point_at(first_point + j);
        outside = outside || outside_box(target_of(p));
        precise vec3 decoded;
        if (j == 0u) {
            decoded = job.p0;
        } else if (j == 1u) {
            decoded = p1;
        } else {
            uint code = best_codes[j];
            put_code(j, code);
            matmul_into(g, (chosen * 256u + code) * 9u);
            o = o + step * vec3(g[0], g[3], g[6]);
            decoded = p1 + o;
        }
        squared_error[first_point + j] = squared_error_mm2(decoded, p);
    }
    end_block_words();
    status[b] = clamped | (outside ? STATUS_OUTSIDE : 0u);
}
