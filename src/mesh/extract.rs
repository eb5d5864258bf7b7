//! Surface extraction from a TSDF grid by marching cubes. Each cube of eight
//! voxel centres holds the zero crossings on its twelve edges; on each of its
//! six faces the crossings are joined in pairs by segments, and the segments
//! chain into closed polygons inside the cube, triangulated as fans. A face
//! with two diagonal inside corners is ambiguous: the asymptotic decider
//! (the sign of the bilinear interpolant's saddle) picks whether its inside
//! corners are joined. Every rule reads only the face's four values, so
//! neighbouring cubes cut their shared face alike and the surface is closed
//! wherever the volume is observed. (The case table follows from these rules
//! instead of being written out: 256 cases, no holes.) Vertices are shared
//! per grid edge; cubes with an unobserved corner (weight 0, or in a block
//! that is not allocated) hold none.
use super::tsdf::BLOCK;
use super::{TriMesh, TsdfGrid};
use rayon::prelude::*;
use std::collections::HashMap;

/// The cube's faces, corners (bits x | y << 1 | z << 2) counter-clockwise
/// seen from outside the cube: -x, +x, -y, +y, -z, +z.
const FACES: [[u8; 4]; 6] = [
    [0, 4, 6, 2],
    [1, 3, 7, 5],
    [0, 1, 5, 4],
    [2, 6, 7, 3],
    [0, 2, 3, 1],
    [4, 5, 7, 6],
];

/// A vertex of the extracted surface: the crossing on a grid edge (the
/// voxels' storage indices, lower first), shared by the cubes around the edge, or
/// the centre of one cube's polygon (by its index in its block's list).
#[derive(Clone, Copy)]
enum Vertex {
    Edge(u32, u32),
    Centre(u32),
}

/// One block's cubes: triangles, and the polygon centres they use.
#[derive(Default)]
struct BlockCubes {
    triangles: Vec<[Vertex; 3]>,
    centres: Vec<([f32; 3], [u8; 3])>,
}

pub fn extract(grid: &TsdfGrid) -> TriMesh {
    // Each cube belongs to the block of its lowest corner; its other corners
    // may lie in neighbouring blocks, so blocks join without seams.
    let parts: Vec<BlockCubes> = grid
        .blocks
        .par_iter()
        .map(|b| {
            let mut part = BlockCubes::default();
            let corner = b.map(|c| c * BLOCK);
            for k in corner[2]..corner[2] + BLOCK {
                for j in corner[1]..corner[1] + BLOCK {
                    for i in corner[0]..corner[0] + BLOCK {
                        cube(grid, [i, j, k], &mut part);
                    }
                }
            }
            part
        })
        .collect();
    let mut mesh = TriMesh::default();
    let mut vertex_of: HashMap<(u32, u32), u32> = HashMap::new();
    for part in parts {
        let base = mesh.positions.len() as u32;
        for (pos, colour) in part.centres {
            mesh.positions.push(pos);
            mesh.colors.push(colour);
        }
        for tri in part.triangles {
            mesh.triangles.push(tri.map(|v| match v {
                Vertex::Centre(c) => base + c,
                Vertex::Edge(a, b) => *vertex_of.entry((a, b)).or_insert_with(|| {
                    let (pos, colour) = crossing(grid, a, b);
                    mesh.positions.push(pos);
                    mesh.colors.push(colour);
                    (mesh.positions.len() - 1) as u32
                }),
            }));
        }
    }
    mesh.compute_normals();
    mesh
}

/// Zero crossing on the edge between voxels a and b (storage indices):
/// position and colour.
fn crossing(grid: &TsdfGrid, a: u32, b: u32) -> ([f32; 3], [u8; 3]) {
    let (fa, fb) = (grid.tsdf[a as usize], grid.tsdf[b as usize]);
    let t = (fa / (fa - fb)).clamp(0.0, 1.0);
    let pa = grid.centre(grid.coords(a as usize));
    let pb = grid.centre(grid.coords(b as usize));
    let ca = grid.colour[a as usize].to_le_bytes();
    let cb = grid.colour[b as usize].to_le_bytes();
    (
        [0, 1, 2].map(|c| pa[c] + t * (pb[c] - pa[c])),
        [0, 1, 2].map(|c| (ca[c] as f32 + t * (cb[c] as f32 - ca[c] as f32)).round() as u8),
    )
}

/// Index of the cube edge between corners a and b (which differ in one bit):
/// the lower corner times 3 plus the axis.
fn edge_slot(a: u8, b: u8) -> usize {
    let (lo, hi) = (a.min(b), a.max(b));
    3 * lo as usize + (hi ^ lo).trailing_zeros() as usize
}

/// The crossings' polygons for corner values `f`: `next[e]` is the
/// crossing (edge slot) that follows crossing `e`, `u8::MAX` where edge `e`
/// is not crossed.
fn polygon_links(f: &[f32; 8]) -> [u8; 24] {
    // next[e]: the crossing that follows crossing e on its polygon. Walking
    // a face counter-clockwise from outside, an edge where the walk enters
    // the inside starts a segment and the edge where it leaves ends it, so
    // each crossing starts one segment (on one of its two faces) and ends
    // one (on the other), and the polygons wind outwards.
    let mut next = [u8::MAX; 24];
    let ins = |c: u8| f[c as usize] < 0.0;
    for face in FACES {
        let cut = |a: usize| edge_slot(face[a % 4], face[(a + 1) % 4]);
        let inside: Vec<usize> = (0..4).filter(|&a| ins(face[a])).collect();
        match inside.len() {
            0 | 4 => {}
            2 if inside[1] - inside[0] == 2 => {
                // Ambiguous: two diagonal corners inside. The bilinear
                // interpolant's saddle decides whether they are joined.
                let v = face.map(|c| f[c as usize] as f64);
                let saddle = (v[0] * v[2] - v[1] * v[3]) / (v[0] + v[2] - v[1] - v[3]);
                let joined = saddle < 0.0;
                for (a, &corner) in face.iter().enumerate() {
                    // Separate: a segment around each inside corner; joined:
                    // one around each outside corner.
                    if ins(corner) == joined {
                        continue;
                    }
                    let (from, to) = if joined {
                        (cut(a), cut(a + 3))
                    } else {
                        (cut(a + 3), cut(a))
                    };
                    next[from] = to as u8;
                }
            }
            _ => {
                // One inside arc: enters at the edge before its first
                // corner, leaves at the edge after its last.
                let first = (0..4)
                    .find(|&a| ins(face[a]) && !ins(face[(a + 3) % 4]))
                    .unwrap();
                let mut last = first;
                while ins(face[(last + 1) % 4]) {
                    last += 1;
                }
                next[cut(first + 3)] = cut(last) as u8;
            }
        }
    }
    next
}

fn cube(grid: &TsdfGrid, [i, j, k]: [u32; 3], out: &mut BlockCubes) {
    let mut idx = [0u32; 8];
    let mut f = [0f32; 8];
    let mut inside = 0;
    for c in 0..8u32 {
        let Some(v) = grid.slot_index(i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1)) else {
            return;
        };
        if grid.weight[v] <= 0.0 {
            return;
        }
        idx[c as usize] = v as u32;
        f[c as usize] = grid.tsdf[v];
        inside += (f[c as usize] < 0.0) as u32;
    }
    if inside == 0 || inside == 8 {
        return;
    }
    let next = polygon_links(&f);
    let grid_edge = |slot: usize| {
        let (lo, axis) = (slot / 3, slot % 3);
        let (a, b) = (idx[lo], idx[lo | (1 << axis)]);
        Vertex::Edge(a.min(b), a.max(b))
    };
    let mut done = [false; 24];
    for start in 0..24 {
        if next[start] == u8::MAX || done[start] {
            continue;
        }
        let mut slots = Vec::with_capacity(12);
        let mut e = start;
        while !done[e] {
            done[e] = true;
            slots.push(e);
            e = next[e] as usize;
        }
        let mut tris = Vec::with_capacity(slots.len() - 2);
        if triangulate(&slots, &mut tris) {
            out.triangles
                .extend(tris.into_iter().map(|t| t.map(grid_edge)));
            continue;
        }
        // No such triangulation (a few polygons that wind around the cube):
        // a fan from the polygon's centre, which lies on no face.
        let corners: Vec<Vertex> = slots.iter().map(|&e| grid_edge(e)).collect();
        let points: Vec<_> = corners
            .iter()
            .map(|v| match *v {
                Vertex::Edge(a, b) => crossing(grid, a, b),
                Vertex::Centre(_) => unreachable!("polygon corners are edge crossings"),
            })
            .collect();
        let mean = |c: usize| points.iter().map(|p| p.0[c]).sum::<f32>() / points.len() as f32;
        let tint = |c: usize| {
            (points.iter().map(|p| p.1[c] as f32).sum::<f32>() / points.len() as f32).round() as u8
        };
        let centre = Vertex::Centre(out.centres.len() as u32);
        out.centres.push(([0, 1, 2].map(mean), [0, 1, 2].map(tint)));
        for w in 0..corners.len() {
            out.triangles
                .push([centre, corners[w], corners[(w + 1) % corners.len()]]);
        }
    }
}

/// Triangles of the polygon (cube edge slots in order) whose inner edges
/// join corners on no common cube face. A polygon that crosses a face twice
/// could otherwise get an edge, or a whole triangle, lying in that face,
/// which the neighbouring cube's polygon would use too: four triangles on
/// one edge. A fan from the first corner where that works; otherwise the
/// triangle on the first edge is searched for among those that leave
/// triangulable halves (the polygons have at most 12 corners).
fn triangulate(polygon: &[usize], out: &mut Vec<[usize; 3]>) -> bool {
    let n = polygon.len();
    if n < 3 {
        return true;
    }
    let apart = |x: usize, y: usize| CUBE_EDGE_FACES[x] & CUBE_EDGE_FACES[y] == 0;
    let (a, b) = (polygon[0], polygon[1]);
    for k in 2..n {
        let c = polygon[k];
        if (k > 2 && !apart(b, c)) || (k < n - 1 && !apart(c, a)) {
            continue;
        }
        let mark = out.len();
        out.push([a, b, c]);
        let rest: Vec<usize> = polygon[k..].iter().copied().chain([a]).collect();
        if triangulate(&polygon[1..=k], out) && triangulate(&rest, out) {
            return true;
        }
        out.truncate(mark);
    }
    false
}

/// The faces (bits in `FACES` order) each cube edge slot lies on.
const CUBE_EDGE_FACES: [u8; 24] = {
    let mut out = [0u8; 24];
    let mut f = 0;
    while f < 6 {
        let mut a = 0;
        while a < 4 {
            let (c0, c1) = (FACES[f][a], FACES[f][(a + 1) % 4]);
            let (lo, hi) = if c0 < c1 { (c0, c1) } else { (c1, c0) };
            out[3 * lo as usize + (hi ^ lo).trailing_zeros() as usize] |= 1 << f;
            a += 1;
        }
        f += 1;
    }
    out
};
