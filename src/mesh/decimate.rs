//! Mesh simplification by edge collapses ordered by quadric error (Garland
//! and Heckbert): every vertex carries the sum of the squared-distance
//! quadrics of the planes of its faces; the cheapest edge is collapsed into
//! the point that minimises the joined quadric, until the cheapest costs
//! more than the tolerance. A collapse is refused when it would change the
//! topology (the link condition), flip or squash a face, or move an open
//! boundary, so a closed mesh stays closed with the same genus.
use super::TriMesh;
use glam::DVec3;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Symmetric 4x4 quadric: xx xy xz xw yy yz yw zz zw ww.
#[derive(Clone, Copy, Default)]
struct Quadric([f64; 10]);

impl Quadric {
    fn plane(n: DVec3, d: f64) -> Self {
        let [a, b, c] = n.to_array();
        Quadric([
            a * a,
            a * b,
            a * c,
            a * d,
            b * b,
            b * c,
            b * d,
            c * c,
            c * d,
            d * d,
        ])
    }

    fn add(self, o: Quadric) -> Quadric {
        let mut q = self.0;
        for (x, y) in q.iter_mut().zip(o.0) {
            *x += y;
        }
        Quadric(q)
    }

    fn error(&self, p: DVec3) -> f64 {
        let q = &self.0;
        let [x, y, z] = p.to_array();
        q[0] * x * x
            + 2.0 * q[1] * x * y
            + 2.0 * q[2] * x * z
            + 2.0 * q[3] * x
            + q[4] * y * y
            + 2.0 * q[5] * y * z
            + 2.0 * q[6] * y
            + q[7] * z * z
            + 2.0 * q[8] * z
            + q[9]
    }

    /// The point of least error, when the quadric pins one down.
    fn minimiser(&self) -> Option<DVec3> {
        let q = &self.0;
        let m =
            glam::DMat3::from_cols_array(&[q[0], q[1], q[2], q[1], q[4], q[5], q[2], q[5], q[7]]);
        let det = m.determinant();
        let scale = q[0] + q[4] + q[7];
        if det.abs() <= 1e-9 * scale * scale * scale {
            return None;
        }
        Some(m.inverse() * DVec3::new(-q[3], -q[6], -q[8]))
    }
}

#[derive(PartialEq)]
struct Candidate {
    cost: f64,
    a: u32,
    b: u32,
    /// The endpoints' versions when the cost was computed (stale after a
    /// collapse touches either).
    stamp: (u32, u32),
}

impl Eq for Candidate {}

impl Ord for Candidate {
    fn cmp(&self, o: &Self) -> Ordering {
        // Cheapest first from the max-heap.
        o.cost
            .total_cmp(&self.cost)
            .then((o.a, o.b).cmp(&(self.a, self.b)))
    }
}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

struct Simplifier {
    positions: Vec<DVec3>,
    colours: Vec<[f64; 3]>,
    quadrics: Vec<Quadric>,
    faces: Vec<[u32; 3]>,
    alive: Vec<bool>,
    /// Faces around each vertex (dead ones are skipped and pruned).
    around: Vec<Vec<u32>>,
    version: Vec<u32>,
    /// Vertices on an open boundary never move.
    locked: Vec<bool>,
}

impl Simplifier {
    fn new(mesh: &TriMesh) -> Self {
        let n = mesh.positions.len();
        let positions: Vec<DVec3> = mesh
            .positions
            .iter()
            .map(|p| DVec3::from_array(p.map(f64::from)))
            .collect();
        let colours = (0..n)
            .map(|i| mesh.colors.get(i).map_or([200.0; 3], |c| c.map(f64::from)))
            .collect();
        let mut quadrics = vec![Quadric::default(); n];
        let mut around = vec![Vec::new(); n];
        let mut edges = std::collections::HashMap::new();
        for (f, t) in mesh.triangles.iter().enumerate() {
            let p = t.map(|v| positions[v as usize]);
            let normal = (p[1] - p[0]).cross(p[2] - p[0]);
            let twice_area = normal.length();
            if twice_area > 0.0 {
                let n = normal / twice_area;
                // Area-weighted, so that many small faces do not outvote a big one.
                let q = Quadric::plane(n, -n.dot(p[0]));
                let weighted = Quadric(q.0.map(|x| x * 0.5 * twice_area));
                for &v in t {
                    quadrics[v as usize] = quadrics[v as usize].add(weighted);
                }
            }
            for e in 0..3 {
                around[t[e] as usize].push(f as u32);
                let (a, b) = (t[e], t[(e + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_insert(0u32) += 1;
            }
        }
        let mut locked = vec![false; n];
        for (&(a, b), &count) in &edges {
            if count != 2 {
                locked[a as usize] = true;
                locked[b as usize] = true;
            }
        }
        Simplifier {
            positions,
            colours,
            quadrics,
            faces: mesh.triangles.clone(),
            alive: vec![true; mesh.triangles.len()],
            around,
            version: vec![0; n],
            locked,
        }
    }

    fn neighbours(&self, v: u32) -> Vec<u32> {
        let mut out: Vec<u32> = self.around[v as usize]
            .iter()
            .filter(|&&f| self.alive[f as usize])
            .flat_map(|&f| self.faces[f as usize])
            .filter(|&w| w != v)
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }

    /// Where the edge (a, b) would collapse to, and at what cost.
    fn plan(&self, a: u32, b: u32) -> (f64, DVec3) {
        let q = self.quadrics[a as usize].add(self.quadrics[b as usize]);
        let (pa, pb) = (self.positions[a as usize], self.positions[b as usize]);
        let mid = 0.5 * (pa + pb);
        let mut best = (q.error(mid), mid);
        for p in [Some(pa), Some(pb), q.minimiser()].into_iter().flatten() {
            let e = q.error(p);
            if e < best.0 {
                best = (e, p);
            }
        }
        (best.0.max(0.0), best.1)
    }

    fn candidate(&self, a: u32, b: u32) -> Option<Candidate> {
        if self.locked[a as usize] || self.locked[b as usize] {
            return None;
        }
        let (a, b) = (a.min(b), a.max(b));
        let (cost, _) = self.plan(a, b);
        Some(Candidate {
            cost,
            a,
            b,
            stamp: (self.version[a as usize], self.version[b as usize]),
        })
    }

    /// Collapses b into a at p if that keeps the mesh valid.
    fn collapse(&mut self, a: u32, b: u32, p: DVec3) -> bool {
        let (na, nb) = (self.neighbours(a), self.neighbours(b));
        let shared = na.iter().filter(|v| nb.binary_search(v).is_ok()).count();
        let faces_on_edge: Vec<u32> = self.around[a as usize]
            .iter()
            .copied()
            .filter(|&f| self.alive[f as usize] && self.faces[f as usize].contains(&b))
            .collect();
        // Link condition: the edge's two faces are the only ones joining a and b.
        if faces_on_edge.len() != 2 || shared != 2 {
            return false;
        }
        // A tetrahedron would fold into two copies of one triangle.
        if na.len() + nb.len() - shared - 2 < 3 {
            return false;
        }
        // No surviving face may flip or collapse to a sliver.
        for &v in &[a, b] {
            for &f in &self.around[v as usize] {
                if !self.alive[f as usize] || faces_on_edge.contains(&f) {
                    continue;
                }
                let t = self.faces[f as usize];
                let old = t.map(|w| self.positions[w as usize]);
                let new = t.map(|w| {
                    if w == a || w == b {
                        p
                    } else {
                        self.positions[w as usize]
                    }
                });
                let n_old = (old[1] - old[0]).cross(old[2] - old[0]);
                let n_new = (new[1] - new[0]).cross(new[2] - new[0]);
                let (l_old, l_new) = (n_old.length(), n_new.length());
                if l_new <= 1e-12 * l_old.max(1e-30) || n_old.dot(n_new) < 0.3 * l_old * l_new {
                    return false;
                }
            }
        }
        let t = {
            let (pa, pb) = (self.positions[a as usize], self.positions[b as usize]);
            let ab = pb - pa;
            ((p - pa).dot(ab) / ab.length_squared().max(1e-30)).clamp(0.0, 1.0)
        };
        for c in 0..3 {
            let (ca, cb) = (self.colours[a as usize][c], self.colours[b as usize][c]);
            self.colours[a as usize][c] = ca + t * (cb - ca);
        }
        for f in faces_on_edge {
            self.alive[f as usize] = false;
        }
        let moved: Vec<u32> = std::mem::take(&mut self.around[b as usize]);
        for &f in &moved {
            if self.alive[f as usize] {
                for w in &mut self.faces[f as usize] {
                    if *w == b {
                        *w = a;
                    }
                }
                self.around[a as usize].push(f);
            }
        }
        let alive = &self.alive;
        self.around[a as usize].retain(|&f| alive[f as usize]);
        self.positions[a as usize] = p;
        self.quadrics[a as usize] = self.quadrics[a as usize].add(self.quadrics[b as usize]);
        self.version[a as usize] += 1;
        self.version[b as usize] += 1;
        true
    }
}

/// Simplifies `mesh` while every collapse stays within `tolerance` (a
/// distance: the collapse's quadric error, an area-weighted sum of squared
/// distances to the original faces, at most tolerance² times the area of
/// the faces around the edge).
pub fn decimate(mesh: &TriMesh, tolerance: f32) -> TriMesh {
    let mut s = Simplifier::new(mesh);
    let area_around = |s: &Simplifier, a: u32, b: u32| -> f64 {
        let mut faces: Vec<u32> = s.around[a as usize]
            .iter()
            .chain(&s.around[b as usize])
            .copied()
            .filter(|&f| s.alive[f as usize])
            .collect();
        faces.sort_unstable();
        faces.dedup();
        faces
            .iter()
            .map(|&f| {
                let p = s.faces[f as usize].map(|w| s.positions[w as usize]);
                0.5 * (p[1] - p[0]).cross(p[2] - p[0]).length()
            })
            .sum()
    };
    let limit = (tolerance as f64).powi(2);
    let mut heap = BinaryHeap::new();
    for t in &mesh.triangles {
        for e in 0..3 {
            let (a, b) = (t[e], t[(e + 1) % 3]);
            if a < b {
                heap.extend(s.candidate(a, b));
            }
        }
    }
    while let Some(c) = heap.pop() {
        if c.stamp != (s.version[c.a as usize], s.version[c.b as usize]) {
            continue;
        }
        let (cost, p) = s.plan(c.a, c.b);
        if cost > limit * area_around(&s, c.a, c.b) {
            continue;
        }
        if !s.collapse(c.a, c.b, p) {
            continue;
        }
        for w in s.neighbours(c.a) {
            heap.extend(s.candidate(c.a, w));
        }
    }
    // Compact: surviving faces and the vertices they use.
    let mut remap = vec![u32::MAX; s.positions.len()];
    let mut out = TriMesh::default();
    for (f, t) in s.faces.iter().enumerate() {
        if !s.alive[f] {
            continue;
        }
        out.triangles.push(t.map(|v| {
            if remap[v as usize] == u32::MAX {
                remap[v as usize] = out.positions.len() as u32;
                out.positions
                    .push(s.positions[v as usize].as_vec3().to_array());
                out.colors
                    .push(s.colours[v as usize].map(|x| x.round().clamp(0.0, 255.0) as u8));
            }
            remap[v as usize]
        }));
    }
    out.compute_normals();
    out
}
