//! Connectivity derived from the triangles: unique edges, the faces on each edge (3+ at
//! junctions where a wall meets the outer surfaces), vertex neighbours, face pairs sharing an
//! edge, connected components.

use std::collections::HashMap;

/// Compressed rows: row `i` is `items[offsets[i]..offsets[i + 1]]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Rows {
    /// Start of each row in `items`, plus one final end.
    pub offsets: Vec<u32>,
    /// All rows' items, row after row.
    pub items: Vec<u32>,
}

impl Rows {
    fn from_lists(lists: Vec<Vec<u32>>) -> Self {
        let mut offsets = Vec::with_capacity(lists.len() + 1);
        offsets.push(0);
        let mut items = Vec::new();
        for list in lists {
            items.extend(list);
            offsets.push(items.len() as u32);
        }
        Self { offsets, items }
    }

    /// Row `i`.
    pub fn row(&self, i: usize) -> &[u32] {
        &self.items[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Edges and adjacency of a triangle set, numbered independently of hashing (edges sorted),
/// so everything built on it (subdivision's midpoint indices, losses' edge lists) is
/// deterministic.
#[derive(Clone, Debug, PartialEq)]
pub struct Topology {
    /// Unique undirected edges `[lo, hi]`, sorted.
    pub edges: Vec<[u32; 2]>,
    /// Faces incident to each edge, in face order.
    pub edge_faces: Rows,
    /// Edge ids of each face: edge k joins corners k and k+1.
    pub face_edges: Vec<[u32; 3]>,
    /// Sorted neighbour vertices of each vertex.
    pub vertex_neighbors: Rows,
}

impl Topology {
    /// The topology of `triangles` over `num_vertices` vertices (unused vertices get empty
    /// neighbour rows).
    pub fn new(num_vertices: usize, triangles: &[[u32; 3]]) -> Self {
        let mut index: HashMap<[u32; 2], u32> = HashMap::with_capacity(triangles.len() * 3 / 2);
        let mut keyed: Vec<[u32; 2]> = Vec::new();
        let mut face_edges = Vec::with_capacity(triangles.len());
        for t in triangles {
            let mut fe = [0; 3];
            for k in 0..3 {
                let key = edge_key(t[k], t[(k + 1) % 3]);
                fe[k] = *index.entry(key).or_insert_with(|| {
                    keyed.push(key);
                    keyed.len() as u32 - 1
                });
            }
            face_edges.push(fe);
        }
        // Renumber edges in sorted order so the topology is independent of hashing.
        let mut order: Vec<u32> = (0..keyed.len() as u32).collect();
        order.sort_by_key(|&e| keyed[e as usize]);
        let mut rank = vec![0u32; keyed.len()];
        for (new, &old) in order.iter().enumerate() {
            rank[old as usize] = new as u32;
        }
        let edges: Vec<[u32; 2]> = order.iter().map(|&e| keyed[e as usize]).collect();
        for fe in &mut face_edges {
            *fe = fe.map(|e| rank[e as usize]);
        }
        let mut edge_lists = vec![Vec::new(); edges.len()];
        for (f, fe) in face_edges.iter().enumerate() {
            for &e in fe {
                edge_lists[e as usize].push(f as u32);
            }
        }
        let mut neighbours = vec![Vec::new(); num_vertices];
        for &[a, b] in &edges {
            neighbours[a as usize].push(b);
            neighbours[b as usize].push(a);
        }
        for n in &mut neighbours {
            n.sort_unstable();
        }
        Self {
            edges,
            edge_faces: Rows::from_lists(edge_lists),
            face_edges,
            vertex_neighbors: Rows::from_lists(neighbours),
        }
    }

    /// Every unordered pair of faces that share an edge, non-manifold edges included (an
    /// edge with k faces gives k(k-1)/2 pairs), as PyTorch3D's normal consistency uses them.
    pub fn face_pairs(&self) -> Vec<[u32; 2]> {
        let mut pairs = Vec::new();
        for e in 0..self.edges.len() {
            let faces = self.edge_faces.row(e);
            for (i, &f) in faces.iter().enumerate() {
                for &g in &faces[i + 1..] {
                    pairs.push([f, g]);
                }
            }
        }
        pairs
    }

    /// Component id of every face, faces being connected when they share an edge; ids are
    /// numbered in order of first appearance. Returns (ids, number of components).
    pub fn face_components(&self) -> (Vec<u32>, usize) {
        let n = self.face_edges.len();
        let mut sets = DisjointSets::new(n);
        for e in 0..self.edges.len() {
            let faces = self.edge_faces.row(e);
            for w in faces.windows(2) {
                sets.union(w[0], w[1]);
            }
        }
        sets.labels()
    }
}

/// The undirected edge (a, b) as `[lo, hi]`.
pub fn edge_key(a: u32, b: u32) -> [u32; 2] {
    if a < b { [a, b] } else { [b, a] }
}

/// Union–find with path halving.
pub struct DisjointSets {
    parent: Vec<u32>,
}

impl DisjointSets {
    /// `n` singleton sets.
    pub fn new(n: usize) -> Self {
        Self {
            parent: (0..n as u32).collect(),
        }
    }

    /// The representative of `x`'s set (the smallest member ever united into it).
    pub fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let grand = self.parent[self.parent[x as usize] as usize];
            self.parent[x as usize] = grand;
            x = grand;
        }
        x
    }

    /// Merges the sets of `a` and `b`.
    pub fn union(&mut self, a: u32, b: u32) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            self.parent[ra.max(rb) as usize] = ra.min(rb);
        }
    }

    /// Dense labels in order of first appearance, and their count.
    pub fn labels(&mut self) -> (Vec<u32>, usize) {
        let mut dense: HashMap<u32, u32> = HashMap::new();
        let labels = (0..self.parent.len() as u32)
            .map(|x| {
                let root = self.find(x);
                let next = dense.len() as u32;
                *dense.entry(root).or_insert(next)
            })
            .collect();
        (labels, dense.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::two_tets;

    #[test]
    fn two_glued_tetrahedra() {
        let m = two_tets();
        let t = Topology::new(m.num_vertices(), &m.triangles);
        // 5 vertices: edges of two tets (6 + 6) minus the 3 shared ones.
        assert_eq!(t.edges.len(), 9);
        // The three wall edges are junctions with 3 faces; the rest have 2.
        let mut counts: Vec<usize> = (0..t.edges.len())
            .map(|e| t.edge_faces.row(e).len())
            .collect();
        counts.sort();
        assert_eq!(counts, vec![2, 2, 2, 2, 2, 2, 3, 3, 3]);
        // Pairs: 6 manifold edges give 1 each, 3 junction edges give 3 each.
        assert_eq!(t.face_pairs().len(), 6 + 9);
        assert_eq!(t.vertex_neighbors.row(0), &[1, 2, 3, 4]);
        assert_eq!(t.vertex_neighbors.row(3), &[0, 1, 2]);
        assert_eq!(t.face_components(), (vec![0; 7], 1));
    }

    #[test]
    fn separate_triangles_are_separate_components() {
        let t = Topology::new(6, &[[0, 1, 2], [3, 4, 5], [2, 1, 0]]);
        let (ids, n) = t.face_components();
        assert_eq!(n, 2);
        assert_eq!(ids, vec![0, 1, 0]);
    }
}
