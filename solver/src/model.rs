//! A model ready to solve: reference nodes, element blocks, lumped mass, constraints, loaded
//! node sets, and the node → slot incidence list used for deterministic assembly.
//!
//! Models with averaged-volume tets (tet4_anp, tet4_ianp) evaluate forces in two passes: each
//! such tet writes one scalar (V0 J or V0 p), the [`NodalAverage`] sums them per node through a
//! tet-only incidence list and divides by the nodes' reference volume, then the element pass reads
//! the nodal field (element::tet4). Models without them skip the first pass entirely.

use rayon::prelude::*;

use crate::element::tet4::Volumetric;
use crate::element::{Block, ElementCheck, Energies};

/// Load curves s(τ), τ = t/T clamped to [0, 1] (docs/algorithms.md §2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Curve {
    /// s(τ) = 10τ³ − 15τ⁴ + 6τ⁵: zero velocity and acceleration at both ends.
    Smooth345 { duration: f64 },
    /// s(τ) = τ.
    Linear { duration: f64 },
    /// s = 1 from the start (fixed DOFs, or a value held from t = 0).
    Constant,
}

impl Curve {
    pub fn value(&self, t: f64) -> f64 {
        match *self {
            Curve::Smooth345 { duration } => {
                let s = (t / duration).clamp(0.0, 1.0);
                s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
            }
            Curve::Linear { duration } => (t / duration).clamp(0.0, 1.0),
            Curve::Constant => 1.0,
        }
    }
    /// Largest |ds/dt| over the curve (for load-rate diagnostics).
    pub fn max_rate(&self) -> f64 {
        match *self {
            Curve::Smooth345 { duration } => 1.875 / duration,
            Curve::Linear { duration } => 1.0 / duration,
            Curve::Constant => 0.0,
        }
    }
    pub fn duration(&self) -> f64 {
        match *self {
            Curve::Smooth345 { duration } | Curve::Linear { duration } => duration,
            Curve::Constant => 0.0,
        }
    }
}

/// Prescribed DOFs, struct of arrays: u[node][dof] = value · curve(t). Fixed DOFs have value 0.
#[derive(Debug, Clone, Default)]
pub struct Constraints {
    pub node: Vec<u32>,
    pub dof: Vec<u8>,
    pub value: Vec<f64>,
    pub curve: Vec<Curve>,
}

impl Constraints {
    pub fn len(&self) -> usize {
        self.node.len()
    }
    pub fn is_empty(&self) -> bool {
        self.node.is_empty()
    }
    pub fn push(&mut self, node: usize, dof: usize, value: f64, curve: Curve) {
        self.node.push(node as u32);
        self.dof.push(dof as u8);
        self.value.push(value);
        self.curve.push(curve);
    }
    /// Impose the constraints at time t on u.
    pub fn apply(&self, t: f64, u: &mut [[f64; 3]]) {
        for k in 0..self.len() {
            u[self.node[k] as usize][self.dof[k] as usize] = self.value[k] * self.curve[k].value(t);
        }
    }
    /// Mask of constrained DOFs per node.
    pub fn mask(&self, num_nodes: usize) -> Vec<[bool; 3]> {
        let mut m = vec![[false; 3]; num_nodes];
        for k in 0..self.len() {
            m[self.node[k] as usize][self.dof[k] as usize] = true;
        }
        m
    }
}

/// Mirror symmetry of the answer (`solver.mirror_symmetry`, DR only): the mesh is its own mirror
/// image about the plane x_axis = `plane` (the mid-plane of its bounding box), and the
/// displacement field is held mirror-symmetric, u(S X) = S u(X) with S the reflection, by
/// projecting every DR update onto that subspace. For a symmetric load the symmetric
/// equilibrium is a solution; projecting removes the round-off asymmetry from which DR would
/// otherwise leave an unstable symmetric branch (a column compressed past buckling) for a
/// buckled one. It changes nothing in a symmetric state, and the projection is orthogonal in the
/// mass inner product (mirror nodes have equal masses), so DR runs on the symmetric subspace.
#[derive(Debug, Clone)]
pub struct Mirror {
    /// The axis normal to the plane (0, 1, 2: x, y, z).
    pub axis: usize,
    /// The plane's position along the axis [m].
    pub plane: f64,
    /// Node pairs (a, b), a < b, b the mirror image of a.
    pub pairs: Vec<[u32; 2]>,
    /// Nodes on the plane (their own image): their normal component is held at 0.
    pub on_plane: Vec<u32>,
    /// The image of every node.
    pub image: Vec<u32>,
}

impl Mirror {
    /// Pair every node with its mirror image about the bounding box's mid-plane normal to
    /// `axis` (within 1e-8 of the box diagonal); the first node without an image is the error.
    pub fn new(nodes: &[[f64; 3]], axis: usize) -> std::result::Result<Mirror, usize> {
        let (lo, hi) = crate::mesh::bounds(nodes);
        let diag = (0..3).map(|d| (hi[d] - lo[d]).powi(2)).sum::<f64>().sqrt().max(f64::MIN_POSITIVE);
        let tol = 1e-8 * diag;
        let plane = 0.5 * (lo[axis] + hi[axis]);
        let key = |x: &[f64; 3]| -> [i64; 3] { std::array::from_fn(|d| ((x[d] - lo[d]) / tol).round() as i64) };
        let mut grid: std::collections::HashMap<[i64; 3], Vec<u32>> = std::collections::HashMap::new();
        for (i, x) in nodes.iter().enumerate() {
            grid.entry(key(x)).or_default().push(i as u32);
        }
        let (mut pairs, mut on_plane, mut image) = (Vec::new(), Vec::new(), Vec::with_capacity(nodes.len()));
        for (a, x) in nodes.iter().enumerate() {
            let mut m = *x;
            m[axis] = 2.0 * plane - x[axis];
            let k = key(&m);
            // The image's cell and its neighbours (a coordinate near a cell boundary).
            let mut best: Option<(f64, u32)> = None;
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let Some(cands) = grid.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) else { continue };
                        for &b in cands {
                            let y = nodes[b as usize];
                            let dist = (0..3).map(|d| (y[d] - m[d]).powi(2)).sum::<f64>().sqrt();
                            if dist <= tol && best.is_none_or(|(bd, _)| dist < bd) {
                                best = Some((dist, b));
                            }
                        }
                    }
                }
            }
            let Some((_, b)) = best else { return Err(a) };
            image.push(b);
            if b as usize == a {
                on_plane.push(b);
            } else if (a as u32) < b {
                pairs.push([a as u32, b]);
            }
        }
        // Duplicate nodes could pair a with b and b with c: the pairing must be an involution.
        if let Some(a) = (0..nodes.len()).find(|&a| image[image[a] as usize] as usize != a) {
            return Err(a);
        }
        Ok(Mirror { axis, plane, pairs, on_plane, image })
    }

    /// Project u onto the mirror-symmetric fields: each pair gets the mean of u(a) and S u(b).
    pub fn project(&self, u: &mut [[f64; 3]]) {
        let n = self.axis;
        for &[a, b] in &self.pairs {
            let (a, b) = (a as usize, b as usize);
            for d in 0..3 {
                if d == n {
                    let v = 0.5 * (u[a][d] - u[b][d]);
                    u[a][d] = v;
                    u[b][d] = -v;
                } else {
                    let v = 0.5 * (u[a][d] + u[b][d]);
                    u[a][d] = v;
                    u[b][d] = v;
                }
            }
        }
        for &a in &self.on_plane {
            u[a as usize][n] = 0.0;
        }
    }

    /// The largest mirror-antisymmetric part of u: max over pairs and components of
    /// |u(a) − S u(b)| / 2, and |u_n| on the plane (0 for a symmetric field).
    pub fn asymmetry(&self, u: &[[f64; 3]]) -> f64 {
        let n = self.axis;
        let mut m = 0.0f64;
        for &[a, b] in &self.pairs {
            for d in 0..3 {
                let s = if d == n { -1.0 } else { 1.0 };
                m = m.max(0.5 * (u[a as usize][d] - s * u[b as usize][d]).abs());
            }
        }
        for &a in &self.on_plane {
            m = m.max(u[a as usize][n].abs());
        }
        m
    }
}

/// A node set whose reaction force resultant is reported.
#[derive(Debug, Clone)]
pub struct LoadedSet {
    pub name: String,
    pub nodes: Vec<usize>,
}

/// node → slots incidence (CSR): the slots of node n are `slots[offsets[n]..offsets[n+1]]`,
/// in increasing slot order, so the per-node sum has a fixed order.
#[derive(Debug, Clone, Default)]
pub struct Incidence {
    pub offsets: Vec<u32>,
    pub slots: Vec<u32>,
}

/// One nodal average (ANP: volume ratios J_a = Σ v_e / Σ V0_e; IANP: pressures
/// p_a = Σ V0_e p_e / Σ V0_e) over all tets of that formulation around each node, across blocks
/// and materials. The element values are numbered block after block over `blocks`.
#[derive(Debug, Clone)]
pub struct NodalAverage {
    pub kind: Volumetric,
    /// Member blocks (indices into `Model::blocks`) and the first element value of each.
    pub blocks: Vec<usize>,
    pub value_offsets: Vec<usize>,
    /// Total number of element values.
    pub num_values: usize,
    /// node → element values (CSR over the group's numbering, increasing: a fixed sum order).
    pub incidence: Incidence,
    /// 1 / Σ V0_e over the node's tets in the group (0 for nodes outside it).
    pub inv_volume: Vec<f64>,
}

impl NodalAverage {
    fn new(kind: Volumetric, blocks: &[Block], n: usize) -> Option<Self> {
        let members: Vec<usize> = (0..blocks.len()).filter(|&bi| blocks[bi].nodal_average() == Some(kind)).collect();
        if members.is_empty() {
            return None;
        }
        let mut value_offsets = Vec::with_capacity(members.len());
        let mut total = 0;
        let mut count = vec![0u32; n + 1];
        for &bi in &members {
            value_offsets.push(total);
            total += blocks[bi].len();
            for e in 0..blocks[bi].len() {
                for &node in blocks[bi].element_nodes(e) {
                    count[node as usize + 1] += 1;
                }
            }
        }
        for i in 0..n {
            count[i + 1] += count[i];
        }
        let mut fill = count.clone();
        let mut values = vec![0u32; count[n] as usize];
        let mut volume = vec![0.0; n];
        for (k, &bi) in members.iter().enumerate() {
            let b = &blocks[bi];
            for e in 0..b.len() {
                let v0 = b.element_volume(e);
                for &node in b.element_nodes(e) {
                    values[fill[node as usize] as usize] = (value_offsets[k] + e) as u32;
                    fill[node as usize] += 1;
                    volume[node as usize] += v0;
                }
            }
        }
        let inv_volume = volume.iter().map(|&v| if v > 0.0 { 1.0 / v } else { 0.0 }).collect();
        Some(NodalAverage {
            kind,
            blocks: members,
            value_offsets,
            num_values: total,
            incidence: Incidence { offsets: count, slots: values },
            inv_volume,
        })
    }
}

#[derive(Debug, Clone)]
pub struct Model {
    pub nodes: Vec<[f64; 3]>,
    pub blocks: Vec<Block>,
    /// First slot of each block in the global slot buffer.
    pub slot_offsets: Vec<usize>,
    pub incidence: Incidence,
    /// Lumped nodal mass [kg] (physical density).
    pub mass: Vec<f64>,
    pub constraints: Constraints,
    pub loaded_sets: Vec<LoadedSet>,
    /// The nodal averages the blocks need (empty without ANP/IANP blocks: no first pass).
    pub averages: Vec<NodalAverage>,
    /// Per block, the index of its average in `averages`.
    pub block_average: Vec<Option<usize>>,
    /// Contact with a rigid master surface, enforced by the integrators after each
    /// displacement update (None: no contact code runs).
    pub contact: Option<std::sync::Arc<crate::contact::Contact>>,
    /// Mirror symmetry held by the DR updates ([`Mirror`]; None: not imposed).
    pub mirror: Option<std::sync::Arc<Mirror>>,
    /// The mesh file's id of each element, in the solver's element order (empty: the mesh has
    /// none, it was generated), so that diagnoses name elements as the file does.
    pub element_ids: Vec<u64>,
    /// The mesh file's tag of each node (empty: node ids are 0-based indices).
    pub node_ids: Vec<u64>,
}

/// Scratch for force evaluation, created once per run (no allocation in the time loop).
#[derive(Debug, Clone)]
pub struct Workspace {
    pub slots: Vec<[f64; 3]>,
    pub chunk_checks: Vec<Vec<ElementCheck>>,
    /// Per nodal average: the element values (pass 1) ...
    pub average_values: Vec<Vec<f64>>,
    /// ... and the nodal field the element pass reads (one value per node).
    pub average_nodal: Vec<Vec<f64>>,
}

/// Nodes per parallel work item in node loops.
pub const NODE_CHUNK: usize = 2048;

/// Slot arrays above this size are gathered with software prefetch ([`Model::gather_into`]).
/// The gather reads each node's slots where its elements wrote them, a few scattered 24-byte
/// reads per node; while the step's data fit in the last-level cache the out-of-order core hides
/// their latency, beyond it they wait on memory. Measured on the 2-core EPYC (32 MiB L3), `tled
/// bench`, interleaved runs, min of 4–5: at 59³ hexes (205,379, 39 MB of slots) on 2 threads the
/// gather went from 16.7 to 12.8 ns per element, the hex8_ui DR iteration from 66.6 to 64.2 (66.9
/// to 59.9 in an earlier, env-switched build) and its TLED step from 76.2 to 73.2; tet4 at 40³ (384,000 tets,
/// 37 MB) did not change (its gather is 6 ns). At 16³ (0.8 MB) on 1 thread the prefetch cost
/// 3.5 % of the step, and on the 31,104-hex brain model (6 MB) it changed nothing measurable.
/// 16 MiB: about 87,000 hex8 or 175,000 tet4 elements.
pub const PREFETCH_SLOT_BYTES: usize = 16 << 20;

/// How many nodes ahead [`Model::gather_into`] prefetches (16 and 4 measured: 16 was faster).
pub const PREFETCH_NODES: usize = 16;

/// A hint to bring the cache line at `p` closer; no effect on any value (and a no-op off x86-64).
#[inline(always)]
fn prefetch_read<T>(p: *const T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch does not access memory: an address outside the allocation is ignored.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p.cast::<i8>())
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

impl Model {
    /// Assemble a model from precomputed blocks: builds the incidence list and lumped mass.
    pub fn new(
        nodes: Vec<[f64; 3]>,
        blocks: Vec<Block>,
        constraints: Constraints,
        loaded_sets: Vec<LoadedSet>,
    ) -> Self {
        let n = nodes.len();
        let mut slot_offsets = Vec::with_capacity(blocks.len());
        let mut total = 0usize;
        let mut count = vec![0u32; n + 1];
        for b in &blocks {
            slot_offsets.push(total);
            for e in 0..b.len() {
                for &node in b.element_nodes(e) {
                    count[node as usize + 1] += 1;
                }
            }
            total += b.len() * b.nodes_per_element();
        }
        for i in 0..n {
            count[i + 1] += count[i];
        }
        let offsets = count.clone();
        let mut fill = count;
        let mut slots = vec![0u32; total];
        for (bi, b) in blocks.iter().enumerate() {
            let npe = b.nodes_per_element();
            for e in 0..b.len() {
                for (a, &node) in b.element_nodes(e).iter().enumerate() {
                    let s = slot_offsets[bi] + e * npe + a;
                    slots[fill[node as usize] as usize] = s as u32;
                    fill[node as usize] += 1;
                }
            }
        }
        let mut mass = vec![0.0; n];
        for b in &blocks {
            b.accumulate_mass(&mut mass);
        }
        let averages: Vec<NodalAverage> = [Volumetric::NodalVolume, Volumetric::NodalPressure, Volumetric::NodalStrain]
            .into_iter()
            .filter_map(|kind| NodalAverage::new(kind, &blocks, n))
            .collect();
        let block_average =
            blocks.iter().map(|b| b.nodal_average().and_then(|k| averages.iter().position(|a| a.kind == k))).collect();
        Model {
            nodes,
            blocks,
            slot_offsets,
            incidence: Incidence { offsets, slots },
            mass,
            constraints,
            loaded_sets,
            averages,
            block_average,
            contact: None,
            mirror: None,
            element_ids: Vec::new(),
            node_ids: Vec::new(),
        }
    }

    /// How messages name element `e` (the solver's global element index).
    pub fn element_label(&self, e: usize) -> String {
        crate::mesh::element_label(&self.element_ids, e)
    }
    /// How messages name node `i`.
    pub fn node_label(&self, i: usize) -> String {
        crate::mesh::node_label(&self.node_ids, i)
    }

    pub fn num_nodes(&self) -> usize {
        self.nodes.len()
    }
    pub fn num_elements(&self) -> usize {
        self.blocks.iter().map(|b| b.len()).sum()
    }
    pub fn workspace(&self) -> Workspace {
        let total = self.blocks.iter().map(|b| b.len() * b.nodes_per_element()).sum();
        Workspace {
            slots: vec![[0.0; 3]; total],
            chunk_checks: self.blocks.iter().map(|b| vec![ElementCheck::NONE; b.num_chunks()]).collect(),
            average_values: self.averages.iter().map(|a| vec![0.0; a.num_values]).collect(),
            average_nodal: self.averages.iter().map(|_| vec![0.0; self.num_nodes()]).collect(),
        }
    }

    /// Internal nodal forces F(u) into `f` (deterministic: element pass, then per-node gather;
    /// with ANP/IANP blocks, the nodal averages first).
    pub fn internal_forces_into(&self, u: &[[f64; 3]], ws: &mut Workspace, f: &mut [[f64; 3]]) -> ElementCheck {
        if !self.averages.is_empty() {
            self.nodal_averages_into(u, &mut ws.average_values, &mut ws.average_nodal);
        }
        let mut check = ElementCheck::NONE;
        let mut rest: &mut [[f64; 3]] = &mut ws.slots;
        for ((b, chunks), avg) in self.blocks.iter().zip(ws.chunk_checks.iter_mut()).zip(&self.block_average) {
            let (mine, tail) = rest.split_at_mut(b.len() * b.nodes_per_element());
            rest = tail;
            let nodal: &[f64] = match avg {
                Some(g) => &ws.average_nodal[*g],
                None => &[],
            };
            check = check.merge(b.forces_into(u, nodal, mine, chunks));
        }
        self.gather_into(&ws.slots, f);
        check
    }

    /// Pass 1 of the averaged formulations: for each [`NodalAverage`], the element values
    /// (V0 J or V0 p) and then the nodal field J_a or p_a = inv_volume[a] Σ values, summed in
    /// CSR order (deterministic). Buffers as in [`Workspace`].
    pub fn nodal_averages_into(&self, u: &[[f64; 3]], values: &mut [Vec<f64>], nodal: &mut [Vec<f64>]) {
        for ((avg, vals), out) in self.averages.iter().zip(values.iter_mut()).zip(nodal.iter_mut()) {
            for (k, &bi) in avg.blocks.iter().enumerate() {
                let b = &self.blocks[bi];
                let start = avg.value_offsets[k];
                b.volumetric_values_into(u, &mut vals[start..start + b.len()]);
            }
            let (inc, vals) = (&avg.incidence, &vals[..]);
            let body = |c: usize, o: &mut [f64]| {
                let first = c * NODE_CHUNK;
                for (k, on) in o.iter_mut().enumerate() {
                    let n = first + k;
                    let mut s = 0.0;
                    for &v in &inc.slots[inc.offsets[n] as usize..inc.offsets[n + 1] as usize] {
                        s += vals[v as usize];
                    }
                    *on = s * avg.inv_volume[n];
                }
            };
            if rayon::current_num_threads() == 1 || out.len() <= NODE_CHUNK {
                for (c, o) in out.chunks_mut(NODE_CHUNK).enumerate() {
                    body(c, o);
                }
            } else {
                out.par_chunks_mut(NODE_CHUNK).enumerate().for_each(|(c, o)| body(c, o));
            }
        }
    }

    /// f[n] = Σ slots of n, in CSR order. On a model whose slot array is larger than
    /// [`PREFETCH_SLOT_BYTES`], each node's loop first prefetches the slots of the node
    /// [`PREFETCH_NODES`] ahead ([`Model::gather_with`]): the sums, and their order, are the same.
    pub fn gather_into(&self, slots: &[[f64; 3]], f: &mut [[f64; 3]]) {
        self.gather_with(slots, f, std::mem::size_of_val(slots) > PREFETCH_SLOT_BYTES);
    }

    /// [`Model::gather_into`] with the prefetch chosen by the caller (tests: both give the same
    /// bits).
    pub fn gather_with(&self, slots: &[[f64; 3]], f: &mut [[f64; 3]], prefetch: bool) {
        let inc = &self.incidence;
        let nodes = inc.offsets.len() - 1;
        let body = |c: usize, out: &mut [[f64; 3]]| {
            let first = c * NODE_CHUNK;
            for (k, fo) in out.iter_mut().enumerate() {
                let n = first + k;
                if prefetch && n + PREFETCH_NODES < nodes {
                    let m = n + PREFETCH_NODES;
                    for &slot in &inc.slots[inc.offsets[m] as usize..inc.offsets[m + 1] as usize] {
                        prefetch_read(slots.as_ptr().wrapping_add(slot as usize));
                    }
                }
                let mut s = [0.0; 3];
                for &slot in &inc.slots[inc.offsets[n] as usize..inc.offsets[n + 1] as usize] {
                    let v = slots[slot as usize];
                    s[0] += v[0];
                    s[1] += v[1];
                    s[2] += v[2];
                }
                *fo = s;
            }
        };
        if rayon::current_num_threads() == 1 || f.len() <= NODE_CHUNK {
            for (c, out) in f.chunks_mut(NODE_CHUNK).enumerate() {
                body(c, out);
            }
        } else {
            f.par_chunks_mut(NODE_CHUNK).enumerate().for_each(|(c, out)| body(c, out));
        }
    }

    /// Energies at `u`. With ANP/IANP blocks this allocates the averaging scratch: time loops
    /// use [`Model::energies_with`].
    pub fn energies(&self, u: &[[f64; 3]]) -> Energies {
        Energies::total(&self.block_energies(u))
    }

    /// Energies at `u`, using the workspace's averaging buffers (no allocation but the
    /// per-block partial sums).
    pub fn energies_with(&self, u: &[[f64; 3]], ws: &mut Workspace) -> Energies {
        if !self.averages.is_empty() {
            self.nodal_averages_into(u, &mut ws.average_values, &mut ws.average_nodal);
        }
        Energies::total(&self.per_block_energies(u, &ws.average_nodal))
    }

    /// Each block's energies at `u`, in block order (with ANP/IANP blocks this allocates the
    /// averaging scratch; for summaries and diagnoses).
    pub fn block_energies(&self, u: &[[f64; 3]]) -> Vec<Energies> {
        if self.averages.is_empty() {
            return self.per_block_energies(u, &[]);
        }
        let mut values: Vec<Vec<f64>> = self.averages.iter().map(|a| vec![0.0; a.num_values]).collect();
        let mut nodal: Vec<Vec<f64>> = self.averages.iter().map(|_| vec![0.0; self.num_nodes()]).collect();
        self.nodal_averages_into(u, &mut values, &mut nodal);
        self.per_block_energies(u, &nodal)
    }

    fn per_block_energies(&self, u: &[[f64; 3]], nodal: &[Vec<f64>]) -> Vec<Energies> {
        self.blocks
            .par_iter()
            .zip(&self.block_average)
            .map(|(b, avg)| b.energies(u, avg.map_or(&[][..], |g| &nodal[g][..])))
            .collect()
    }

    /// Smallest element critical time step and the element that sets it.
    pub fn critical_dt(&self) -> (f64, usize) {
        self.blocks
            .iter()
            .map(|b| b.critical_dt())
            .fold((f64::INFINITY, usize::MAX), |a, b| if b.0 < a.0 { b } else { a })
    }

    /// Which block a global element index is in, and its local index.
    pub fn locate_element(&self, e: usize) -> Option<(usize, usize)> {
        self.blocks.iter().enumerate().find_map(|(bi, b)| {
            let first = b.first_element();
            (e >= first && e < first + b.len()).then(|| (bi, e - first))
        })
    }

    /// Resultant of the internal forces over each loaded set: the reaction the supports apply.
    pub fn reactions(&self, f_int: &[[f64; 3]]) -> Vec<[f64; 3]> {
        self.loaded_sets
            .iter()
            .map(|s| {
                let mut r = [0.0; 3];
                for &n in &s.nodes {
                    for d in 0..3 {
                        r[d] += f_int[n][d];
                    }
                }
                r
            })
            .collect()
    }

    /// Per-element J and von Mises stress, in global element order.
    pub fn element_fields(&self, u: &[[f64; 3]]) -> (Vec<f64>, Vec<f64>) {
        let ne = self.num_elements();
        let mut j = vec![0.0; ne];
        let mut vm = vec![0.0; ne];
        for b in &self.blocks {
            let r = b.first_element()..b.first_element() + b.len();
            b.element_fields_into(u, &mut j[r.clone()], &mut vm[r]);
        }
        (j, vm)
    }
}
