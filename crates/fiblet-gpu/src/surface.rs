//! Closed triangle meshes as cut regions: an exact inside test (ray parity, the reference) and
//! the signed distance grid the GPU samples (exact distances at the nodes, so that culling can
//! bound the distance anywhere by the 1-Lipschitz rule).

use glam::Vec3;

/// A triangle mesh in RAS+ mm. It should be closed (watertight) for inside tests to mean
/// anything; orientation does not matter (the tests count crossings).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriMesh {
    pub vertices: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    /// Checks that every index names a vertex and that there is at least one triangle.
    pub fn validate(&self) -> Result<(), String> {
        if self.triangles.is_empty() {
            return Err("the mesh has no triangles".into());
        }
        let n = self.vertices.len() as u64;
        for (i, t) in self.triangles.iter().enumerate() {
            if let Some(&v) = t.iter().find(|&&v| u64::from(v) >= n) {
                return Err(format!(
                    "triangle {i} names vertex {v}, but the mesh has {n} vertices"
                ));
            }
        }
        if let Some(i) = self
            .vertices
            .iter()
            .position(|v| !v.iter().all(|c| c.is_finite()))
        {
            return Err(format!("vertex {i} is not finite"));
        }
        Ok(())
    }

    pub fn bounds(&self) -> (Vec3, Vec3) {
        let mut lo = Vec3::splat(f32::INFINITY);
        let mut hi = Vec3::splat(f32::NEG_INFINITY);
        for v in &self.vertices {
            lo = lo.min(Vec3::from(*v));
            hi = hi.max(Vec3::from(*v));
        }
        (lo, hi)
    }

    fn triangle(&self, i: usize) -> [Vec3; 3] {
        self.triangles[i].map(|v| Vec3::from(self.vertices[v as usize]))
    }

    /// Whether `p` lies inside the closed mesh: crossings of a ray from `p` counted in f64, the
    /// ray's direction chosen off every axis so that it meets no edge of ordinary meshes.
    pub fn contains(&self, p: [f32; 3]) -> bool {
        let dir = [0.8017837, 0.2672612, 0.5345225f64];
        let o = p.map(f64::from);
        let mut crossings = 0u32;
        for i in 0..self.triangles.len() {
            let t = self
                .triangle(i)
                .map(|v| [v.x as f64, v.y as f64, v.z as f64]);
            if ray_hits(o, dir, t) {
                crossings += 1;
            }
        }
        crossings % 2 == 1
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Möller–Trumbore: the ray o + s·d, s > 0, crosses the triangle.
fn ray_hits(o: [f64; 3], d: [f64; 3], t: [[f64; 3]; 3]) -> bool {
    let e1 = sub(t[1], t[0]);
    let e2 = sub(t[2], t[0]);
    let pv = cross(d, e2);
    let det = dot(e1, pv);
    if det.abs() < 1e-300 {
        return false;
    }
    let inv = 1.0 / det;
    let tv = sub(o, t[0]);
    let u = dot(tv, pv) * inv;
    if !(0.0..=1.0).contains(&u) {
        return false;
    }
    let qv = cross(tv, e1);
    let v = dot(d, qv) * inv;
    if v < 0.0 || u + v > 1.0 {
        return false;
    }
    dot(e2, qv) * inv > 0.0
}

/// Distance from `p` to the triangle `t` (Ericson, Real-Time Collision Detection 5.1.5).
fn point_triangle_distance(p: Vec3, t: [Vec3; 3]) -> f32 {
    let [a, b, c] = t;
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return ap.length();
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return bp.length();
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (p - (a + ab * v)).length();
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return cp.length();
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (p - (a + ac * w)).length();
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (p - (b + (c - b) * w)).length();
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    (p - (a + ab * v + ac * w)).length()
}

/// A bounding-volume hierarchy over the triangles, for nearest-distance queries.
struct Bvh {
    nodes: Vec<BvhNode>,
    order: Vec<u32>,
}

struct BvhNode {
    lo: Vec3,
    hi: Vec3,
    /// Leaf: first index into `order` and count; inner: children at `first` and `first + 1`.
    first: u32,
    count: u32,
}

impl Bvh {
    fn new(mesh: &TriMesh) -> Bvh {
        let mut order: Vec<u32> = (0..mesh.triangles.len() as u32).collect();
        let boxes: Vec<(Vec3, Vec3)> = (0..mesh.triangles.len())
            .map(|i| {
                let t = mesh.triangle(i);
                (t[0].min(t[1]).min(t[2]), t[0].max(t[1]).max(t[2]))
            })
            .collect();
        let mut nodes = vec![BvhNode {
            lo: Vec3::ZERO,
            hi: Vec3::ZERO,
            first: 0,
            count: 0,
        }];
        let mut stack = vec![(0usize, 0usize, order.len())];
        while let Some((node, start, end)) = stack.pop() {
            let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
            for &t in &order[start..end] {
                lo = lo.min(boxes[t as usize].0);
                hi = hi.max(boxes[t as usize].1);
            }
            nodes[node].lo = lo;
            nodes[node].hi = hi;
            if end - start <= 4 {
                nodes[node].first = start as u32;
                nodes[node].count = (end - start) as u32;
                continue;
            }
            let size = hi - lo;
            let axis = if size.x >= size.y && size.x >= size.z {
                0
            } else if size.y >= size.z {
                1
            } else {
                2
            };
            let slice = &mut order[start..end];
            let mid = slice.len() / 2;
            slice.select_nth_unstable_by(mid, |&a, &b| {
                let ca = (boxes[a as usize].0 + boxes[a as usize].1)[axis];
                let cb = (boxes[b as usize].0 + boxes[b as usize].1)[axis];
                ca.total_cmp(&cb)
            });
            let child = nodes.len();
            nodes[node].first = child as u32;
            nodes[node].count = 0;
            for _ in 0..2 {
                nodes.push(BvhNode {
                    lo: Vec3::ZERO,
                    hi: Vec3::ZERO,
                    first: 0,
                    count: 0,
                });
            }
            stack.push((child, start, start + mid));
            stack.push((child + 1, start + mid, end));
        }
        Bvh { nodes, order }
    }

    fn nearest(&self, mesh: &TriMesh, p: Vec3) -> f32 {
        let box_dist = |n: &BvhNode| (n.lo - p).max(p - n.hi).max(Vec3::ZERO).length();
        let mut best = f32::INFINITY;
        let mut stack = vec![0usize];
        while let Some(i) = stack.pop() {
            let n = &self.nodes[i];
            if box_dist(n) >= best {
                continue;
            }
            if n.count > 0 {
                for &t in &self.order[n.first as usize..(n.first + n.count) as usize] {
                    best = best.min(point_triangle_distance(p, mesh.triangle(t as usize)));
                }
            } else {
                let (a, b) = (n.first as usize, n.first as usize + 1);
                let (da, db) = (box_dist(&self.nodes[a]), box_dist(&self.nodes[b]));
                // Nearer child last, so it is popped first.
                if da < db {
                    stack.extend([b, a]);
                } else {
                    stack.extend([a, b]);
                }
            }
        }
        best
    }
}

/// Signed distances (mm, negative inside) of a closed mesh on a regular grid of nodes that
/// covers the mesh with a margin of two nodes.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceSdf {
    pub origin_mm: [f32; 3],
    pub spacing_mm: f32,
    pub dims: [u32; 3],
    /// x fastest, then y, then z.
    pub values: Vec<f32>,
}

/// Nodes along the longest side of the grid of [`SurfaceSdf::build`] by default: 0.4 mm for a
/// 50 mm tumour, 1.3 mm for a whole cortex.
pub const DEFAULT_SDF_NODES: u32 = 128;

impl SurfaceSdf {
    /// Exact distances to the triangles at every node (a BVH), signs from the parity of
    /// crossings along each grid row in x (one sweep a row).
    pub fn build(mesh: &TriMesh, nodes_long_side: u32) -> Result<SurfaceSdf, String> {
        mesh.validate()?;
        let (lo, hi) = mesh.bounds();
        let extent = (hi - lo).max_element().max(1e-3);
        let n_long = nodes_long_side.clamp(8, 512);
        let spacing = extent / (n_long - 5) as f32;
        let origin = lo - Vec3::splat(2.0 * spacing);
        let dims = ((hi - lo) / spacing).ceil().as_uvec3() + glam::UVec3::splat(5);
        let (nx, ny, nz) = (dims.x as usize, dims.y as usize, dims.z as usize);
        let bvh = Bvh::new(mesh);
        let mut values = vec![0f32; nx * ny * nz];
        // Triangles by the (y, z) rows their box covers, for the parity sweep.
        let mut rows: Vec<Vec<u32>> = vec![Vec::new(); ny * nz];
        for i in 0..mesh.triangles.len() {
            let t = mesh.triangle(i);
            let tlo = ((t[0].min(t[1]).min(t[2]) - origin) / spacing).floor();
            let thi = ((t[0].max(t[1]).max(t[2]) - origin) / spacing).ceil();
            let (y0, y1) = (tlo.y.max(0.0) as usize, (thi.y as usize).min(ny - 1));
            let (z0, z1) = (tlo.z.max(0.0) as usize, (thi.z as usize).min(nz - 1));
            for z in z0..=z1 {
                for y in y0..=y1 {
                    rows[z * ny + y].push(i as u32);
                }
            }
        }
        for z in 0..nz {
            for y in 0..ny {
                // Crossings of the row's line, nudged off the grid so that it misses edges.
                let py = f64::from(origin.y) + (y as f64 + 1.3e-4) * f64::from(spacing);
                let pz = f64::from(origin.z) + (z as f64 + 2.7e-4) * f64::from(spacing);
                let mut xs: Vec<f64> = Vec::new();
                for &t in &rows[z * ny + y] {
                    let tri = mesh
                        .triangle(t as usize)
                        .map(|v| [v.x as f64, v.y as f64, v.z as f64]);
                    if let Some(x) = line_x_crossing(py, pz, tri) {
                        xs.push(x);
                    }
                }
                xs.sort_by(f64::total_cmp);
                let mut k = 0usize;
                for x in 0..nx {
                    let px = origin.x + x as f32 * spacing;
                    while k < xs.len() && xs[k] < f64::from(px) {
                        k += 1;
                    }
                    let inside = k % 2 == 1;
                    let p = Vec3::new(
                        px,
                        origin.y + y as f32 * spacing,
                        origin.z + z as f32 * spacing,
                    );
                    let d = bvh.nearest(mesh, p);
                    values[(z * ny + y) * nx + x] = if inside { -d } else { d };
                }
            }
        }
        Ok(SurfaceSdf {
            origin_mm: origin.to_array(),
            spacing_mm: spacing,
            dims: dims.to_array(),
            values,
        })
    }

    /// The signed distance (mm) at `p`: trilinear inside the grid; outside it, the distance
    /// to the grid's box plus the distance at the nearest point of the box (the surface lies
    /// inside the grid, so this is within the box's distance of the true value, and exact
    /// where the nearest surface point lies straight behind that point).
    pub fn distance(&self, p: [f32; 3]) -> f32 {
        let d = glam::UVec3::from(self.dims);
        let origin = Vec3::from(self.origin_mm);
        let top = origin + (d - 1).as_vec3() * self.spacing_mm;
        let q = Vec3::from(p);
        let clamped = q.clamp(origin, top);
        let outside = (q - clamped).length();
        let v = self.trilinear((clamped - origin) / self.spacing_mm);
        if outside > 0.0 {
            outside + v.max(0.0)
        } else {
            v
        }
    }

    /// The trilinear distance's sign, operation for operation as `mesh_inside` in
    /// shaders/interact.glsl (in mm here; the GPU works in box units).
    pub fn inside(&self, p: [f32; 3]) -> bool {
        let inv = 1.0 / self.spacing_mm;
        let g = (Vec3::from(p) - Vec3::from(self.origin_mm)) * inv;
        let d = glam::UVec3::from(self.dims);
        let top = d.as_vec3() - 1.0;
        if g.cmplt(Vec3::ZERO).any() || g.cmpgt(top).any() {
            return false;
        }
        self.trilinear(g) < 0.0
    }

    /// The distance at grid coordinates `g` (each within [0, nodes − 1]), interpolated as
    /// `mesh_inside` in shaders/interact.glsl does.
    fn trilinear(&self, g: Vec3) -> f32 {
        let d = glam::UVec3::from(self.dims);
        let q = g.as_uvec3().min(d - 2);
        let f = g - q.as_vec3();
        let at = |dx: u32, dy: u32, dz: u32| {
            self.values[(((q.z + dz) * d.y + q.y + dy) * d.x + q.x + dx) as usize]
        };
        let x00 = at(0, 0, 0) + (at(1, 0, 0) - at(0, 0, 0)) * f.x;
        let x10 = at(0, 1, 0) + (at(1, 1, 0) - at(0, 1, 0)) * f.x;
        let x01 = at(0, 0, 1) + (at(1, 0, 1) - at(0, 0, 1)) * f.x;
        let x11 = at(0, 1, 1) + (at(1, 1, 1) - at(0, 1, 1)) * f.x;
        let y0 = x00 + (x10 - x00) * f.y;
        let y1 = x01 + (x11 - x01) * f.y;
        y0 + (y1 - y0) * f.z
    }
}

/// Where the line {y = py, z = pz} crosses the triangle, as its x (f64).
fn line_x_crossing(py: f64, pz: f64, t: [[f64; 3]; 3]) -> Option<f64> {
    // Barycentric coordinates of (py, pz) in the triangle projected on the yz plane.
    let (y0, z0) = (t[0][1], t[0][2]);
    let (y1, z1) = (t[1][1], t[1][2]);
    let (y2, z2) = (t[2][1], t[2][2]);
    let det = (y1 - y0) * (z2 - z0) - (y2 - y0) * (z1 - z0);
    if det.abs() < 1e-300 {
        return None;
    }
    let u = ((py - y0) * (z2 - z0) - (y2 - y0) * (pz - z0)) / det;
    let v = ((y1 - y0) * (pz - z0) - (py - y0) * (z1 - z0)) / det;
    if u < 0.0 || v < 0.0 || u + v > 1.0 {
        return None;
    }
    Some(t[0][0] + u * (t[1][0] - t[0][0]) + v * (t[2][0] - t[0][0]))
}

/// A UV sphere (closed, outward triangles) for tests and examples.
pub fn uv_sphere(centre: [f32; 3], radius: f32, rings: u32, segments: u32) -> TriMesh {
    let c = Vec3::from(centre);
    let mut vertices = vec![(c + Vec3::Z * radius).to_array()];
    for r in 1..rings {
        let theta = std::f32::consts::PI * r as f32 / rings as f32;
        for s in 0..segments {
            let phi = std::f32::consts::TAU * s as f32 / segments as f32;
            let d = Vec3::new(
                theta.sin() * phi.cos(),
                theta.sin() * phi.sin(),
                theta.cos(),
            );
            vertices.push((c + d * radius).to_array());
        }
    }
    vertices.push((c - Vec3::Z * radius).to_array());
    let south = vertices.len() as u32 - 1;
    let ring = |r: u32, s: u32| 1 + (r - 1) * segments + (s % segments);
    let mut triangles = Vec::new();
    for s in 0..segments {
        triangles.push([0, ring(1, s), ring(1, s + 1)]);
        triangles.push([south, ring(rings - 1, s + 1), ring(rings - 1, s)]);
    }
    for r in 1..rings - 1 {
        for s in 0..segments {
            let (a, b, c2, d) = (
                ring(r, s),
                ring(r, s + 1),
                ring(r + 1, s),
                ring(r + 1, s + 1),
            );
            triangles.push([a, c2, d]);
            triangles.push([a, d, b]);
        }
    }
    TriMesh {
        vertices,
        triangles,
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn cube(lo: f32, hi: f32) -> TriMesh {
        let v = |i: u32| {
            [
                if i & 1 == 0 { lo } else { hi },
                if i & 2 == 0 { lo } else { hi },
                if i & 4 == 0 { lo } else { hi },
            ]
        };
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        TriMesh {
            vertices: (0..8).map(v).collect(),
            triangles: quads
                .iter()
                .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
                .collect(),
        }
    }

    #[test]
    fn contains_and_sdf_agree_with_the_analytic_shapes() {
        let m = cube(-10.0, 10.0);
        assert!(m.contains([0.0, 0.0, 0.0]));
        assert!(m.contains([9.9, -9.9, 9.9]));
        assert!(!m.contains([10.1, 0.0, 0.0]));
        let sdf = SurfaceSdf::build(&m, 64).unwrap();
        let mut wrong = 0;
        for i in 0..2000u32 {
            let h = |k: u32| {
                (i.wrapping_mul(2654435761u32.wrapping_add(k * 40503)) % 10007) as f32 / 10007.0
            };
            let p = [h(1) * 30.0 - 15.0, h(2) * 30.0 - 15.0, h(3) * 30.0 - 15.0];
            let dist_to_surface = p
                .iter()
                .map(|c| (c.abs() - 10.0).abs())
                .fold(f32::INFINITY, f32::min);
            if sdf.inside(p) != m.contains(p) && dist_to_surface > sdf.spacing_mm {
                wrong += 1;
            }
        }
        assert_eq!(wrong, 0);
        let s = uv_sphere([5.0, 0.0, 0.0], 8.0, 24, 48);
        let sdf = SurfaceSdf::build(&s, 64).unwrap();
        // Exact distances at the nodes: the node nearest the centre is about −8 mm.
        let g = ((Vec3::new(5.0, 0.0, 0.0) - Vec3::from(sdf.origin_mm)) / sdf.spacing_mm)
            .round()
            .as_uvec3();
        let v = sdf.values[((g.z * sdf.dims[1] + g.y) * sdf.dims[0] + g.x) as usize];
        assert!((v + 8.0).abs() < 0.3, "{v}");
        assert!(s.contains([5.0, 0.0, 0.0]) && !s.contains([14.0, 0.0, 0.0]));
        assert!(sdf.inside([5.0, 7.0, 0.0]) && !sdf.inside([5.0, 8.5, 0.0]));
    }
}
