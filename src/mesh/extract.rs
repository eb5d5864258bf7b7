//! Surface extraction from a TSDF grid by marching tetrahedra: each cube of
//! eight voxel centres is cut into the six tetrahedra of the Kuhn
//! triangulation (the same diagonal on every cube face, so neighbouring cubes
//! agree and the surface is closed wherever the volume is observed), and
//! each tetrahedron holds zero, one or two triangles at the zero crossing.
//! Vertices are shared per grid edge. Cubes with an unobserved corner
//! (weight 0) hold none. (Marching tetrahedra instead of the 256-case cube
//! table: the same surface up to triangulation, no ambiguous cases.)
use super::{TriMesh, TsdfGrid};
use rayon::prelude::*;
use std::collections::HashMap;

/// The six Kuhn tetrahedra of a unit cube: corners as (dx, dy, dz) bits.
const TETS: [[u8; 4]; 6] = {
    // Paths 000 -> +a -> +a+b -> 111 over the permutations (a, b, c).
    const fn bit(axis: u8) -> u8 {
        1 << axis
    }
    let perms = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let mut out = [[0u8; 4]; 6];
    let mut p = 0;
    while p < 6 {
        let [a, b, _] = perms[p];
        out[p] = [0, bit(a), bit(a) | bit(b), 7];
        p += 1;
    }
    out
};

/// A triangle as three grid edges, each (lower voxel index, higher voxel index).
type EdgeTri = [(u32, u32); 3];

pub fn extract(grid: &TsdfGrid) -> TriMesh {
    let [nx, ny, nz] = grid.dims;
    if nx < 2 || ny < 2 || nz < 2 {
        return TriMesh::default();
    }
    let slabs: Vec<Vec<EdgeTri>> = (0..nz - 1)
        .into_par_iter()
        .map(|k| {
            let mut tris = Vec::new();
            for j in 0..ny - 1 {
                for i in 0..nx - 1 {
                    cube(grid, i, j, k, &mut tris);
                }
            }
            tris
        })
        .collect();
    let mut mesh = TriMesh::default();
    let mut vertex_of: HashMap<(u32, u32), u32> = HashMap::new();
    for tri in slabs.into_iter().flatten() {
        let mut t = [0u32; 3];
        for (slot, &(a, b)) in t.iter_mut().zip(&tri) {
            *slot = *vertex_of.entry((a, b)).or_insert_with(|| {
                let (pos, colour) = crossing(grid, a, b);
                mesh.positions.push(pos);
                mesh.colors.push(colour);
                (mesh.positions.len() - 1) as u32
            });
        }
        if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
            mesh.triangles.push(t);
        }
    }
    mesh.compute_normals();
    mesh
}

fn coords(grid: &TsdfGrid, v: u32) -> (u32, u32, u32) {
    let [nx, ny, _] = grid.dims;
    (v % nx, (v / nx) % ny, v / (nx * ny))
}

/// Zero crossing on the edge between voxels a and b: position and colour.
fn crossing(grid: &TsdfGrid, a: u32, b: u32) -> ([f32; 3], [u8; 3]) {
    let (fa, fb) = (grid.tsdf[a as usize], grid.tsdf[b as usize]);
    let t = (fa / (fa - fb)).clamp(0.0, 1.0);
    let (i, j, k) = coords(grid, a);
    let pa = grid.centre(i, j, k);
    let (i, j, k) = coords(grid, b);
    let pb = grid.centre(i, j, k);
    let ca = grid.colour[a as usize].to_le_bytes();
    let cb = grid.colour[b as usize].to_le_bytes();
    (
        [0, 1, 2].map(|c| pa[c] + t * (pb[c] - pa[c])),
        [0, 1, 2].map(|c| (ca[c] as f32 + t * (cb[c] as f32 - ca[c] as f32)).round() as u8),
    )
}

fn cube(grid: &TsdfGrid, i: u32, j: u32, k: u32, out: &mut Vec<EdgeTri>) {
    let mut idx = [0u32; 8];
    let mut f = [0f32; 8];
    let mut inside = 0;
    for c in 0..8u32 {
        let v = grid.index(i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1));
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
    for tet in TETS {
        let v = tet.map(|c| idx[c as usize]);
        let val = tet.map(|c| f[c as usize]);
        tetrahedron(grid, v, val, out);
    }
}

fn edge(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}

fn tetrahedron(grid: &TsdfGrid, v: [u32; 4], f: [f32; 4], out: &mut Vec<EdgeTri>) {
    let ins: Vec<usize> = (0..4).filter(|&i| f[i] < 0.0).collect();
    let outs: Vec<usize> = (0..4).filter(|&i| f[i] >= 0.0).collect();
    let mut tris: Vec<EdgeTri> = Vec::new();
    match ins.len() {
        1 | 3 => {
            let (apex, others) = if ins.len() == 1 {
                (ins[0], &outs)
            } else {
                (outs[0], &ins)
            };
            tris.push([0, 1, 2].map(|e| edge(v[apex], v[others[e]])));
        }
        2 => {
            let (a, b, c, d) = (ins[0], ins[1], outs[0], outs[1]);
            let q = [
                edge(v[a], v[c]),
                edge(v[a], v[d]),
                edge(v[b], v[d]),
                edge(v[b], v[c]),
            ];
            tris.push([q[0], q[1], q[2]]);
            tris.push([q[0], q[2], q[3]]);
        }
        _ => return,
    }
    // Orient every triangle from the inside (negative) towards the outside.
    let centre = |list: &[usize]| {
        let mut s = [0.0f32; 3];
        for &i in list {
            let (x, y, z) = coords(grid, v[i]);
            let p = grid.centre(x, y, z);
            for c in 0..3 {
                s[c] += p[c] / list.len() as f32;
            }
        }
        s
    };
    let (ci, co) = (centre(&ins), centre(&outs));
    let outward = [co[0] - ci[0], co[1] - ci[1], co[2] - ci[2]];
    for mut t in tris {
        let p = t.map(|(a, b)| crossing(grid, a, b).0);
        let n = super::cross(super::sub(p[1], p[0]), super::sub(p[2], p[0]));
        if n[0] * outward[0] + n[1] * outward[1] + n[2] * outward[2] < 0.0 {
            t.swap(1, 2);
        }
        out.push(t);
    }
}
