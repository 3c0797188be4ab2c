//! The lattice of positions a search can reach, the table of every position's 24 children,
//! and the [`Kids`] layout in which the leaf kernel reads the children of a leaf parent.

use crate::model::PARAMS;
use crate::plan::{MoveSet, MAX_HORIZON, N_MOVES};
use std::sync::OnceLock;

/// The h of one node at the 24 children of a parent, parameter-major: `[a][c]` for the four
/// components a = γ, s_x, s_y, s_z (the K component is the constant 1/σ).
pub(super) type Kids = [[f64; N_MOVES]; 4];

/// Components of h stored in [`Kids`], in order.
pub(super) const KID_PARAMS: [usize; 4] = [0, 2, 3, 4];

/// A lattice: its keys, children and leaf parents (see [`lattice`]).
pub(super) type Lattice = (Vec<[i8; 5]>, Vec<u32>, Vec<u32>);

/// The lattice of positions reachable within `horizon` moves, breadth first; the table of each
/// position's 24 children (`u32::MAX` for positions reached only at the last level); and the
/// positions at depth `horizon − 1`, the parents of leaves. It depends on the horizon only, so
/// it is made once per horizon (up to [`MAX_HORIZON`]; `None` beyond) and shared by every tree
/// (a receding horizon builds one per step).
pub(super) fn lattice(horizon: usize) -> Option<&'static Lattice> {
    static MADE: [OnceLock<Lattice>; MAX_HORIZON + 1] =
        [const { OnceLock::new() }; MAX_HORIZON + 1];
    MADE.get(horizon)
        .map(|cell| cell.get_or_init(|| make_lattice(horizon)))
}

fn make_lattice(horizon: usize) -> Lattice {
    // Every coordinate of a key reached within `horizon` moves lies in −horizon..=horizon, so
    // a dense grid indexes the keys.
    let side = 2 * horizon + 1;
    let cell = |k: &[i8; 5]| {
        k.iter().fold(0usize, |a, &c| {
            a * side + (isize::from(c) + horizon as isize) as usize
        })
    };
    let mut index: Vec<u32> = vec![u32::MAX; side.pow(5)];
    let mut keys: Vec<[i8; 5]> = vec![[0; 5]];
    index[cell(&[0; 5])] = 0;
    let mut children: Vec<u32> = vec![u32::MAX; N_MOVES];
    let mut expanded: Vec<bool> = vec![false];
    let mut frontier: Vec<u32> = vec![0];
    let deltas: Vec<[i8; 5]> = (0..N_MOVES).map(MoveSet::lattice).collect();
    let mut parents = frontier.clone();
    for level in 0..horizon {
        if level + 1 == horizon {
            parents = frontier.clone();
        }
        let mut next = Vec::new();
        let mut in_next: Vec<bool> = Vec::new();
        for &p in &frontier {
            let pi = p as usize;
            if !expanded[pi] {
                expanded[pi] = true;
                let key = keys[pi];
                for (m, d) in deltas.iter().enumerate() {
                    let mut k = key;
                    for (kc, dc) in k.iter_mut().zip(d) {
                        *kc += dc;
                    }
                    let slot = &mut index[cell(&k)];
                    if *slot == u32::MAX {
                        keys.push(k);
                        children.extend_from_slice(&[u32::MAX; N_MOVES]);
                        expanded.push(false);
                        *slot = (keys.len() - 1) as u32;
                    }
                    let c = *slot;
                    children[pi * N_MOVES + m] = c;
                }
            }
            in_next.resize(keys.len(), false);
            for m in 0..N_MOVES {
                let c = children[pi * N_MOVES + m] as usize;
                if !in_next[c] {
                    in_next[c] = true;
                    next.push(c as u32);
                }
            }
        }
        frontier = next;
    }
    (keys, children, parents)
}

/// The h of node `j` at the 24 children of `parent`, in the [`Kids`] layout.
pub(super) fn gather(
    children: &[u32],
    grad: &[[f64; PARAMS]],
    nodes: usize,
    parent: usize,
    j: usize,
) -> Kids {
    let mut k = [[0.0; N_MOVES]; 4];
    for c in 0..N_MOVES {
        let h = &grad[children[parent * N_MOVES + c] as usize * nodes + j];
        for (i, &a) in KID_PARAMS.iter().enumerate() {
            k[i][c] = h[a];
        }
    }
    k
}
