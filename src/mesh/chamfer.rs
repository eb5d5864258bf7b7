//! Chamfer distances between point sets (docs/method.md §4): accuracy = mean distance
//! from predicted points to the ground truth, completeness = mean distance
//! from the ground truth to the prediction, overall = their mean. Nearest
//! neighbours by a k-d tree, queried in parallel.
use rayon::prelude::*;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Chamfer {
    pub accuracy: f64,
    pub completeness: f64,
    pub overall: f64,
}

/// A static k-d tree: points reordered so every node owns a contiguous
/// range; leaves hold at most `LEAF` points.
pub struct KdTree {
    points: Vec<[f32; 3]>,
    nodes: Vec<Node>,
}

const LEAF: usize = 12;

enum Node {
    Leaf {
        start: usize,
        end: usize,
    },
    Split {
        axis: usize,
        value: f32,
        left: usize,
        right: usize,
    },
}

impl KdTree {
    pub fn new(points: &[[f32; 3]]) -> Self {
        let mut tree = Self {
            points: points.to_vec(),
            nodes: Vec::new(),
        };
        if !points.is_empty() {
            tree.build(0, points.len());
        }
        tree
    }

    fn build(&mut self, start: usize, end: usize) -> usize {
        let id = self.nodes.len();
        if end - start <= LEAF {
            self.nodes.push(Node::Leaf { start, end });
            return id;
        }
        // Split the widest axis at the median.
        let slice = &mut self.points[start..end];
        let mut lo = [f32::MAX; 3];
        let mut hi = [f32::MIN; 3];
        for p in slice.iter() {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let axis = (0..3)
            .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
            .unwrap();
        let mid = slice.len() / 2;
        slice.select_nth_unstable_by(mid, |p, q| p[axis].total_cmp(&q[axis]));
        let value = slice[mid][axis];
        self.nodes.push(Node::Leaf { start: 0, end: 0 }); // placeholder
        let left = self.build(start, start + mid);
        let right = self.build(start + mid, end);
        self.nodes[id] = Node::Split {
            axis,
            value,
            left,
            right,
        };
        id
    }

    /// Distance from `q` to the nearest point (infinite for an empty tree).
    pub fn nearest(&self, q: [f32; 3]) -> f32 {
        if self.nodes.is_empty() {
            return f32::INFINITY;
        }
        let mut best = f32::INFINITY;
        self.search(0, q, &mut best);
        best.sqrt()
    }

    fn search(&self, node: usize, q: [f32; 3], best: &mut f32) {
        match self.nodes[node] {
            Node::Leaf { start, end } => {
                for p in &self.points[start..end] {
                    let d = dist2(*p, q);
                    if d < *best {
                        *best = d;
                    }
                }
            }
            Node::Split {
                axis,
                value,
                left,
                right,
            } => {
                let delta = q[axis] - value;
                let (near, far) = if delta < 0.0 {
                    (left, right)
                } else {
                    (right, left)
                };
                self.search(near, q, best);
                if delta * delta < *best {
                    self.search(far, q, best);
                }
            }
        }
    }
}

fn dist2(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

fn mean_nearest(from: &[[f32; 3]], to: &KdTree) -> f64 {
    if from.is_empty() {
        return f64::NAN;
    }
    from.par_iter().map(|&p| to.nearest(p) as f64).sum::<f64>() / from.len() as f64
}

pub fn chamfer(predicted: &[[f32; 3]], truth: &[[f32; 3]]) -> Chamfer {
    let (tp, tt) = (KdTree::new(predicted), KdTree::new(truth));
    let accuracy = mean_nearest(predicted, &tt);
    let completeness = mean_nearest(truth, &tp);
    Chamfer {
        accuracy,
        completeness,
        overall: 0.5 * (accuracy + completeness),
    }
}

/// The same by exhaustive search (the tests' oracle).
pub fn chamfer_brute_force(predicted: &[[f32; 3]], truth: &[[f32; 3]]) -> Chamfer {
    let mean = |from: &[[f32; 3]], to: &[[f32; 3]]| {
        from.iter()
            .map(|&p| {
                to.iter()
                    .map(|&q| dist2(p, q))
                    .fold(f32::INFINITY, f32::min)
                    .sqrt() as f64
            })
            .sum::<f64>()
            / from.len() as f64
    };
    let accuracy = mean(predicted, truth);
    let completeness = mean(truth, predicted);
    Chamfer {
        accuracy,
        completeness,
        overall: 0.5 * (accuracy + completeness),
    }
}
