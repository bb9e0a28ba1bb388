//! Static equilibrium by a Newton–Krylov method (`solver.type = "newton"`): F(u) = 0 on the
//! free DOFs, the prescribed displacements scaled by a load factor λ from 0 to 1.
//!
//! Dynamic relaxation needs a number of iterations that grows with the number of elements across
//! the model (its rate per iteration is 2√(A0/Am)), while Newton's count does not. For static
//! scenes of a few thousand to a few tens of thousands of nodes, a few sparse factorisations
//! cost less than the thousands of DR iterations they replace. DR and TLED stay the GPU and
//! contact solvers; this one serves scenes without contact and without nodal averaging.
//!
//! **Tangent.** Each element's stiffness K_e = ∂f_e/∂u_e by forward differences of the element's
//! own force kernel ([`crate::element::ElementOps::element_stiffness`]: the same kernels DR and
//! TLED run, so the same discrete problem), symmetrised and assembled over the free DOFs into a
//! compressed-column matrix whose pattern and element scatter are built once.
//!
//! **Linear solve: Newton–Krylov with a lagged factorisation.** Each correction solves
//! K(u) δ = −F(u) by preconditioned conjugate gradients (to [`FORCING`] of the residual), the
//! products K(u) p by forward differences of F along p (one force pass each), the preconditioner
//! a sparse Cholesky factorisation (faer, supernodal, in single precision: half the memory
//! traffic of the triangular solves that dominate, the conjugate gradients staying in double) of
//! the tangent assembled at some earlier state. Its ordering is the one with the least fill of a
//! geometric nested dissection ([`nested_dissection`]: on the cylinder's 19,725 free DOFs it
//! factorises in 0.6 s where faer's default AMD ordering took 1.35 s) and a banded ordering
//! along the longest axis ([`axis_ordering`]: on the slender column 1.76 M entries in L against
//! nested dissection's 2.76 M). Where Cholesky finds that tangent not positive definite,
//! L D Lᵀ without pivoting on the same structure, in double precision; sparse LU only where a
//! pivot of that vanishes. A factorisation costs as much as
//! tens of conjugate-gradient iterations, so it is refreshed only when a correction needed more
//! than [`KRYLOV_REFRESH`] of them, or after a line-search cut; it is carried from one increment
//! to the next. The rule counts iterations, not seconds: a rerun is deterministic.
//!
//! **Increments.** λ goes from 0 to 1 in `increments` equal steps. The first starts with a
//! tangent predictor: the free DOFs' response to the step of the prescribed ones,
//! K_ff Δu_f = −K_fp Δu_p, with K_fp Δu_p the directional difference of F along Δu_p (two force
//! passes, no matrix); the next ones with the secant predictor (the previous increment's change,
//! scaled), which follows a rotation. Each correction is halved while an element inverts (at
//! most 4 times). An increment that fails (an element still inverts, a force is not finite, the
//! corrections grow three times in a row, or `max_iterations` pass) is restored and halved, up
//! to `max_halvings` times, and grown back after two successes, as the oracle does.
//!
//! **Termination.** After correction k, the distance to the solution is estimated as
//! ‖δ_k‖∞ q/(1 − q), q = ‖δ_k‖∞/‖δ_{k−1}‖∞ < 1 (the geometric tail, as DR's estimate; an
//! over-estimate under quadratic convergence; none after the first correction of an increment).
//! The last increment has converged when this is below `tolerance` [m]; the intermediate ones
//! stop at 100 × tolerance (they only have to keep the path).
//!
//! **Stability.** At the converged state the tangent is factorised once more by Cholesky (in
//! double precision): where
//! that fails the equilibrium is not a minimum of the energy (an unstable branch, such as a
//! column compressed past its buckling load on its symmetric path). The run still reports the
//! equilibrium it found, with `tangent_positive_definite = false` and a warning: DR and damped
//! TLED relax to a stable state instead.

use std::time::Instant;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, LdltRef, LltRef, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::linalg::solvers::{Lu, SymbolicLu};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Mat, Side};
use rayon::prelude::*;

use super::{Progress, Status};
use crate::element::ElementCheck;
use crate::error::{Diagnostic, Error, Result};
use crate::model::Model;

/// Relative residual at which the conjugate gradients stop (the forcing term of the inexact
/// Newton iteration: each correction leaves about this share of the linearised residual).
/// Measured on the column's level 6 (8,673 free DOFs) and the cylinder's fine mesh (19,725):
/// 1e-3 / 1e-2 / 1e-1 took 143 / 111 / 114 and 35 / 42 / 40 conjugate-gradient iterations and
/// 6 / 5 / 5 and 4 / 3 / 3 factorisations; 1e-1 needed more Newton corrections (21 against 15).
pub const FORCING: f64 = 1e-2;
/// A correction that needed more conjugate-gradient iterations than this refreshes the
/// preconditioner (assembles and factorises the tangent at the current state). On both meshes
/// above an assembly and factorisation took as long as about 28 conjugate-gradient iterations
/// (a back-solve and a force pass each), and a fresh factor brings the count down to one or
/// two, so a count that recurs about once more before the increment ends pays for it at 14. A
/// fixed count, not a measured time: a rerun takes the same path and gives the same answer.
pub const KRYLOV_REFRESH: usize = 12;
/// Conjugate-gradient iterations per correction at most.
pub const MAX_KRYLOV: usize = 100;

/// Line search: the correction is halved this often at most while an element inverts.
const LINE_SEARCH_HALVINGS: usize = 4;
/// Elements whose stiffness is computed per parallel batch (bounds the scratch memory).
const BATCH: usize = 2048;

#[derive(Debug, Clone, PartialEq)]
pub struct NewtonParams {
    /// Distance to the solution to reach, estimated from the corrections [m].
    pub tolerance: f64,
    /// Newton iterations per increment before the increment counts as failed.
    pub max_iterations: usize,
    /// Initial number of equal load increments.
    pub increments: usize,
    /// Halvings of one increment before the run stops with a diagnosis.
    pub max_halvings: usize,
}

impl Default for NewtonParams {
    fn default() -> Self {
        NewtonParams { tolerance: 1e-5, max_iterations: 30, increments: 1, max_halvings: 8 }
    }
}

/// One converged increment.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct IncrementRecord {
    /// Load factor reached.
    pub load_factor: f64,
    /// Newton corrections (after the predictor).
    pub iterations: usize,
    /// Tangents assembled and factorised in this increment.
    pub factorisations: usize,
    /// The termination estimate at the end [m].
    pub error_estimate: f64,
    /// ‖F_free‖∞ at the end [N].
    pub residual: f64,
}

#[derive(Debug, Clone)]
pub struct NewtonResult {
    pub status: Status,
    pub u: Vec<[f64; 3]>,
    pub f_int: Vec<[f64; 3]>,
    pub reactions: Vec<[f64; 3]>,
    /// Newton corrections over all increments (failed ones included).
    pub iterations: usize,
    /// Tangent assemblies and factorisations (the final stability check included).
    pub factorisations: usize,
    /// Of them, those where Cholesky found the tangent not positive definite: by L D Lᵀ
    /// without pivoting on the same ordering, or by LU where a pivot of that vanished.
    pub ldlt_factorisations: usize,
    pub lu_factorisations: usize,
    /// Internal force passes (residuals, predictors, line searches, Krylov products).
    pub force_passes: usize,
    /// Conjugate-gradient iterations over all corrections.
    pub krylov_iterations: usize,
    /// Halvings of an increment after a failure.
    pub cutbacks: usize,
    pub increments: Vec<IncrementRecord>,
    pub error_estimate: f64,
    /// ‖F_free‖∞ at the end [N], and the largest reaction component for scale [N].
    pub residual: f64,
    pub reaction_scale: f64,
    /// Cholesky of the final tangent succeeded: the equilibrium is stable.
    pub tangent_positive_definite: bool,
    pub free_dofs: usize,
    pub matrix_nonzeros: usize,
    pub wall_seconds: f64,
    /// Seconds in tangent assembly, in factorisation, and in the rest (forces, solves).
    pub assembly_seconds: f64,
    pub factorisation_seconds: f64,
}

impl NewtonResult {
    pub fn converged(&self) -> bool {
        self.status == Status::Converged
    }
}

/// The free DOFs, the matrix pattern over them and each element's scatter into it.
struct System {
    /// Free index of DOF 3·node + d, or u32::MAX where prescribed.
    free: Vec<u32>,
    n: usize,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// Per block: per element, (3·NODES)² positions into the values (u32::MAX: a prescribed row
    /// or column).
    scatter: Vec<Vec<u32>>,
    /// Candidate fill-reducing orderings, `perm[new] = old` free index ([`nested_dissection`],
    /// [`axis_ordering`]); the factorisation takes the one with the least fill.
    orderings: Vec<Vec<usize>>,
}

impl System {
    fn new(model: &Model) -> Self {
        let nn = model.num_nodes();
        let mask = model.constraints.mask(nn);
        let mut free = vec![u32::MAX; 3 * nn];
        let mut n = 0usize;
        for (i, m) in mask.iter().enumerate() {
            for d in 0..3 {
                if !m[d] {
                    free[3 * i + d] = n as u32;
                    n += 1;
                }
            }
        }
        // Node adjacency through the elements (sorted, with the node itself).
        let mut adj: Vec<Vec<u32>> = vec![Vec::new(); nn];
        for b in &model.blocks {
            for e in 0..b.len() {
                let nodes = b.element_nodes(e);
                for &a in nodes {
                    adj[a as usize].extend_from_slice(nodes);
                }
            }
        }
        for a in &mut adj {
            a.sort_unstable();
            a.dedup();
        }
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for i in 0..nn {
            for d in 0..3 {
                if free[3 * i + d] == u32::MAX {
                    continue;
                }
                for &m in &adj[i] {
                    for e in 0..3 {
                        let r = free[3 * m as usize + e];
                        if r != u32::MAX {
                            row_idx.push(r as usize);
                        }
                    }
                }
                col_ptr.push(row_idx.len());
            }
        }
        let mut scatter = Vec::with_capacity(model.blocks.len());
        for b in &model.blocks {
            let k = 3 * b.nodes_per_element();
            let mut s = Vec::with_capacity(b.len() * k * k);
            for e in 0..b.len() {
                let nodes = b.element_nodes(e);
                for r in 0..k {
                    let fr = free[3 * nodes[r / 3] as usize + r % 3];
                    for c in 0..k {
                        let fc = free[3 * nodes[c / 3] as usize + c % 3];
                        if fr == u32::MAX || fc == u32::MAX {
                            s.push(u32::MAX);
                            continue;
                        }
                        let col = &row_idx[col_ptr[fc as usize]..col_ptr[fc as usize + 1]];
                        let at = col.binary_search(&(fr as usize)).expect("pattern holds every element pair");
                        s.push((col_ptr[fc as usize] + at) as u32);
                    }
                }
            }
            scatter.push(s);
        }
        let mut sys = System { free, n, col_ptr, row_idx, scatter, orderings: Vec::new() };
        sys.orderings = vec![nested_dissection(model, &sys, &adj), axis_ordering(model, &sys)];
        sys
    }

    /// The free DOFs of `nodes`, node by node in that order (a node ordering as a DOF ordering).
    fn dof_order(&self, nodes: &[u32]) -> Vec<usize> {
        let mut perm = Vec::with_capacity(self.n);
        for &n in nodes {
            for d in 0..3 {
                let k = self.free[3 * n as usize + d];
                if k != u32::MAX {
                    perm.push(k as usize);
                }
            }
        }
        perm
    }

    fn pattern(&self) -> SymbolicSparseColMatRef<'_, usize> {
        SymbolicSparseColMatRef::new_checked(self.n, self.n, &self.col_ptr, None, &self.row_idx)
    }

    /// The tangent at `u` into `values`; false if an element's stiffness could not be formed.
    fn assemble(&self, model: &Model, u: &[[f64; 3]], values: &mut [f64], scratch: &mut Vec<f64>) -> bool {
        values.iter_mut().for_each(|v| *v = 0.0);
        for (b, scatter) in model.blocks.iter().zip(&self.scatter) {
            let k = 3 * b.nodes_per_element();
            let kk = k * k;
            for start in (0..b.len()).step_by(BATCH) {
                let end = (start + BATCH).min(b.len());
                scratch.resize((end - start) * kk, 0.0);
                let ok = scratch
                    .par_chunks_mut(kk)
                    .enumerate()
                    .map(|(i, ke)| b.element_stiffness(start + i, u, ke))
                    .reduce(|| true, |a, b| a && b);
                if !ok {
                    return false;
                }
                // Serial scatter: a fixed summation order, so the run is deterministic.
                for (i, ke) in scratch.chunks(kk).enumerate() {
                    let pos = &scatter[(start + i) * kk..(start + i + 1) * kk];
                    for (&p, &v) in pos.iter().zip(ke) {
                        if p != u32::MAX {
                            values[p as usize] += v;
                        }
                    }
                }
            }
        }
        true
    }
}

/// Scratch of the conjugate gradients (free-DOF vectors and two nodal arrays).
#[derive(Default)]
struct Krylov {
    x: Vec<f64>,
    r: Vec<f64>,
    z: Vec<f64>,
    p: Vec<f64>,
    w: Vec<f64>,
    f0: Vec<[f64; 3]>,
    up: Vec<[f64; 3]>,
}

impl Krylov {
    fn resize(&mut self, n: usize, nodes: usize) {
        for v in [&mut self.x, &mut self.r, &mut self.z, &mut self.p, &mut self.w] {
            v.resize(n, 0.0);
        }
        self.f0.resize(nodes, [0.0; 3]);
        self.up.resize(nodes, [0.0; 3]);
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The preconditioner: a factorisation of a (lagged) tangent. Cholesky is held in single
/// precision (half the memory traffic of a triangular solve, twice the factorisation's vector
/// width); the conjugate gradients around it run in double precision, so the corrections are as
/// accurate as with a double-precision factor (on the cylinder in as many iterations, on the
/// column 116 against 111).
enum Factor {
    /// Cholesky L under the chosen ordering, over its symbolic.
    Llt(std::sync::Arc<SymbolicCholesky<usize>>, Vec<f32>),
    /// L D Lᵀ without pivoting, over the same symbolic, in double precision: an indefinite
    /// tangent (in single precision its conjugate gradients stalled on the column).
    Ldlt(std::sync::Arc<SymbolicCholesky<usize>>, Vec<f64>),
    /// Double-precision sparse LU: where a pivot of L D Lᵀ vanished.
    Lu(Lu<usize, f64>),
}

impl Factor {
    /// rhs ← M⁻¹ rhs (`tmp`: a single-precision copy, same shape; `mem`: the triangular
    /// solves' scratch, [`solve_scratch`] of the factor's symbolic).
    fn solve(&self, rhs: &mut Mat<f64>, tmp: &mut Mat<f32>, mem: &mut MemBuffer) {
        use faer::linalg::solvers::SolveCore;
        let par = faer::get_global_parallelism();
        match self {
            Factor::Llt(sym, l) => {
                for i in 0..rhs.nrows() {
                    tmp[(i, 0)] = rhs[(i, 0)] as f32;
                }
                LltRef::new(sym, l).solve_in_place_with_conj(faer::Conj::No, tmp.as_mut(), par, MemStack::new(mem));
                for i in 0..rhs.nrows() {
                    rhs[(i, 0)] = tmp[(i, 0)] as f64;
                }
            }
            Factor::Ldlt(sym, l) => {
                LdltRef::new(sym, l).solve_in_place_with_conj(faer::Conj::No, rhs.as_mut(), par, MemStack::new(mem));
            }
            Factor::Lu(f) => f.solve_in_place_with_conj(faer::Conj::No, rhs.as_mut()),
        }
    }
}

/// The scratch of one triangular solve with a factor over `sym`, in either precision: allocated
/// once per run, not per conjugate-gradient iteration.
fn solve_scratch(sym: &SymbolicCholesky<usize>) -> MemBuffer {
    let par = faer::get_global_parallelism();
    MemBuffer::new(sym.solve_in_place_scratch::<f32>(1, par).or(sym.solve_in_place_scratch::<f64>(1, par)))
}

/// Numeric Cholesky (`ldlt` false) or L D Lᵀ without pivoting of `mat` over `sym` into `l`;
/// false where it fails (not positive definite; a vanishing pivot) or leaves a non-finite value.
fn numeric<T: faer::traits::RealField + Copy>(
    sym: &SymbolicCholesky<usize>,
    mat: SparseColMatRef<'_, usize, T>,
    l: &mut [T],
    ldlt: bool,
) -> bool {
    let par = faer::get_global_parallelism();
    let ok = if ldlt {
        let mut buf = MemBuffer::new(sym.factorize_numeric_ldlt_scratch::<T>(par, Default::default()));
        sym.factorize_numeric_ldlt::<T>(
            l,
            mat,
            Side::Lower,
            Default::default(),
            par,
            MemStack::new(&mut buf),
            Default::default(),
        )
        .is_ok()
    } else {
        let mut buf = MemBuffer::new(sym.factorize_numeric_llt_scratch::<T>(par, Default::default()));
        sym.factorize_numeric_llt::<T>(
            l,
            mat,
            Side::Lower,
            Default::default(),
            par,
            MemStack::new(&mut buf),
            Default::default(),
        )
        .is_ok()
    };
    ok && l.iter().all(|v| faer::traits::math_utils::is_finite(v))
}

/// A fill-reducing ordering of the free DOFs by geometric nested dissection of the nodes:
/// split the node set at the median of its longest extent, order each half (recursively)
/// before the separator (the nodes of the first half with a neighbour in the second), and each
/// node's free DOFs together. On these 3-D meshes it leaves less fill than the minimum-degree
/// ordering (AMD): the factorisation is the solver's dominant cost.
fn nested_dissection(model: &Model, sys: &System, adj: &[Vec<u32>]) -> Vec<usize> {
    fn split(nodes: &mut [u32], x: &[[f64; 3]], adj: &[Vec<u32>], mark: &mut [u32], tag: &mut u32, out: &mut Vec<u32>) {
        if nodes.len() <= 32 {
            out.extend_from_slice(nodes);
            return;
        }
        let axis = longest_axis(x, nodes);
        let mid = nodes.len() / 2;
        nodes.select_nth_unstable_by(mid, |a, b| x[*a as usize][axis].total_cmp(&x[*b as usize][axis]));
        // Mark the second half; the separator is the first half's nodes next to it.
        *tag += 1;
        let right_tag = *tag;
        for &n in &nodes[mid..] {
            mark[n as usize] = right_tag;
        }
        let (left, right) = nodes.split_at_mut(mid);
        let mut inner: Vec<u32> = Vec::with_capacity(left.len());
        let mut sep: Vec<u32> = Vec::new();
        for &n in left.iter() {
            if adj[n as usize].iter().any(|&m| mark[m as usize] == right_tag) {
                sep.push(n);
            } else {
                inner.push(n);
            }
        }
        let mut right = right.to_vec();
        split(&mut inner, x, adj, mark, tag, out);
        split(&mut right, x, adj, mark, tag, out);
        out.extend_from_slice(&sep);
    }
    let nn = model.num_nodes();
    let mut nodes: Vec<u32> =
        (0..nn as u32).filter(|&n| (0..3).any(|d| sys.free[3 * n as usize + d] != u32::MAX)).collect();
    let mut order = Vec::with_capacity(nodes.len());
    let (mut mark, mut tag) = (vec![0u32; nn], 0u32);
    split(&mut nodes, &model.nodes, adj, &mut mark, &mut tag, &mut order);
    sys.dof_order(&order)
}

/// A banded ordering: the free DOFs node by node in the order of the nodes' coordinate along
/// the longest extent of the mesh. On a slender body (the column: 6 × 6 × 60 cells) it leaves
/// two thirds of the fill of nested dissection, whose separators there are all cross-sections.
fn axis_ordering(model: &Model, sys: &System) -> Vec<usize> {
    let x = &model.nodes;
    let mut nodes: Vec<u32> = (0..x.len() as u32).collect();
    let axis = longest_axis(x, &nodes);
    // Stable: ties keep the mesh's node order, so the ordering is deterministic.
    nodes.sort_by(|a, b| x[*a as usize][axis].total_cmp(&x[*b as usize][axis]));
    sys.dof_order(&nodes)
}

/// The axis of the largest extent of the points `x[nodes]`.
fn longest_axis(x: &[[f64; 3]], nodes: &[u32]) -> usize {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for &n in nodes {
        for d in 0..3 {
            lo[d] = lo[d].min(x[n as usize][d]);
            hi[d] = hi[d].max(x[n as usize][d]);
        }
    }
    (0..3).max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b]))).unwrap_or(0)
}

/// The solver's state: system, factorisation caches and counters.
struct Solver<'a> {
    model: &'a Model,
    sys: System,
    values: Vec<f64>,
    values32: Vec<f32>,
    scratch: Vec<f64>,
    sym_llt: Option<std::sync::Arc<SymbolicCholesky<usize>>>,
    sym_lu: Option<SymbolicLu<usize>>,
    ws: crate::model::Workspace,
    f: Vec<[f64; 3]>,
    rhs: Mat<f64>,
    rhs32: Mat<f32>,
    /// The triangular solves' scratch ([`solve_scratch`]), made with the symbolic factorisation.
    solve_mem: MemBuffer,
    factorisations: usize,
    ldlt_factorisations: usize,
    lu_factorisations: usize,
    force_passes: usize,
    assembly_seconds: f64,
    factorisation_seconds: f64,
    /// Mean element size (V0^(1/3)) [m]: the scale of the predictor's difference step.
    length: f64,
    /// The preconditioner carried from one increment to the next, and whether it needs a
    /// refresh before the next one.
    factor: Option<Factor>,
    stale: bool,
    krylov: Krylov,
    krylov_iterations: usize,
}

impl<'a> Solver<'a> {
    fn new(model: &'a Model) -> Self {
        let sys = System::new(model);
        let nnz = sys.row_idx.len();
        let n = sys.n;
        let nn = model.num_nodes();
        Solver {
            model,
            values: vec![0.0; nnz],
            values32: Vec::with_capacity(nnz),
            sys,
            scratch: Vec::new(),
            sym_llt: None,
            sym_lu: None,
            ws: model.workspace(),
            f: vec![[0.0; 3]; nn],
            rhs: Mat::zeros(n, 1),
            rhs32: Mat::zeros(n, 1),
            solve_mem: MemBuffer::new(faer::dyn_stack::StackReq::EMPTY),
            factorisations: 0,
            ldlt_factorisations: 0,
            lu_factorisations: 0,
            force_passes: 0,
            assembly_seconds: 0.0,
            factorisation_seconds: 0.0,
            length: mean_element_size(model),
            factor: None,
            stale: false,
            krylov: Krylov::default(),
            krylov_iterations: 0,
        }
    }
}

/// Why an increment failed (for the cutback and, at the last halving, the diagnosis).
#[derive(Debug, Clone)]
enum Failure {
    Element(ElementCheck),
    Singular,
    Diverged(f64),
    Iterations(f64),
}

impl<'a> Solver<'a> {
    fn forces(&mut self, u: &[[f64; 3]]) -> ElementCheck {
        self.force_passes += 1;
        let check = self.model.internal_forces_into(u, &mut self.ws, &mut self.f);
        // Every formulation reports J at its own points; hex8_full also needs its corners.
        match super::dr::corner_inversion(self.model, u) {
            Some(c) if check.ok() => c,
            _ => check,
        }
    }

    /// Assemble the tangent at `u` into `values`, count a factorisation, and return the symbolic
    /// Cholesky (made at the first call, with the candidate ordering of least fill: the
    /// symbolic analysis is cheap beside one numeric factorisation). None: an element's
    /// stiffness could not be formed.
    fn assemble_at(&mut self, u: &[[f64; 3]]) -> Option<std::sync::Arc<SymbolicCholesky<usize>>> {
        let t0 = Instant::now();
        let ok = self.sys.assemble(self.model, u, &mut self.values, &mut self.scratch);
        self.assembly_seconds += t0.elapsed().as_secs_f64();
        if !ok {
            return None;
        }
        self.factorisations += 1;
        let pattern = self.sys.pattern();
        let orderings = &self.sys.orderings;
        let fresh = self.sym_llt.is_none();
        let sym = self
            .sym_llt
            .get_or_insert_with(|| {
                let symbolic = |perm: &Vec<usize>| {
                    let fwd: Box<[usize]> = perm.clone().into_boxed_slice();
                    let mut inv = vec![0usize; fwd.len()];
                    for (new, &old) in fwd.iter().enumerate() {
                        inv[old] = new;
                    }
                    let p = faer::perm::Perm::new_checked(fwd, inv.into_boxed_slice(), perm.len());
                    factorize_symbolic_cholesky(
                        pattern,
                        Side::Lower,
                        SymmetricOrdering::Custom(p.as_ref()),
                        Default::default(),
                    )
                    .expect("symbolic Cholesky")
                };
                std::sync::Arc::new(orderings.iter().map(symbolic).min_by_key(|s| s.len_val()).expect("an ordering"))
            })
            .clone();
        if fresh {
            self.solve_mem = solve_scratch(&sym);
        }
        Some(sym)
    }

    /// The preconditioner at `u`: Cholesky in single precision; where the tangent is not
    /// positive definite, L D Lᵀ without pivoting on the same ordering and supernodes (as cheap
    /// as the Cholesky), in double precision; LU only where a pivot of that vanishes. None:
    /// singular, or an element's stiffness could not be formed.
    fn factorise(&mut self, u: &[[f64; 3]]) -> Option<Factor> {
        let sym = self.assemble_at(u)?;
        let t1 = Instant::now();
        let pattern = self.sys.pattern();
        self.values32.clear();
        self.values32.extend(self.values.iter().map(|&v| v as f32));
        let mut l = vec![0.0f32; sym.len_val()];
        let mat = SparseColMatRef::new(pattern, &self.values);
        let out = if numeric(&sym, SparseColMatRef::new(pattern, &self.values32), &mut l, false) {
            Some(Factor::Llt(sym, l))
        } else {
            drop(l);
            let mut l = vec![0.0f64; sym.len_val()];
            if numeric(&sym, mat, &mut l, true) {
                self.ldlt_factorisations += 1;
                Some(Factor::Ldlt(sym, l))
            } else {
                self.lu_factorisations += 1;
                let sym = self.sym_lu.get_or_insert_with(|| SymbolicLu::try_new(pattern).expect("symbolic LU")).clone();
                Lu::try_new_with_symbolic(sym, mat).ok().map(Factor::Lu)
            }
        };
        self.factorisation_seconds += t1.elapsed().as_secs_f64();
        out
    }

    /// Whether the tangent at `u` is positive definite: its Cholesky factorisation in double
    /// precision succeeds (false too where it cannot be assembled).
    fn positive_definite(&mut self, u: &[[f64; 3]]) -> bool {
        let Some(sym) = self.assemble_at(u) else { return false };
        let t1 = Instant::now();
        let mut l = vec![0.0f64; sym.len_val()];
        let spd = numeric(&sym, SparseColMatRef::new(self.sys.pattern(), &self.values), &mut l, false);
        self.factorisation_seconds += t1.elapsed().as_secs_f64();
        spd
    }

    /// −F on the free DOFs into `rhs`; ‖F_free‖∞.
    fn residual_rhs(&mut self) -> f64 {
        let mut r = 0.0f64;
        for (i, f) in self.f.iter().enumerate() {
            for d in 0..3 {
                let k = self.sys.free[3 * i + d];
                if k != u32::MAX {
                    self.rhs[(k as usize, 0)] = -f[d];
                    r = r.max(f[d].abs());
                }
            }
        }
        r
    }

    /// Add s × the solution in `rhs` to the free DOFs of `u`; ‖s δ‖∞.
    fn add_free(&self, u: &mut [[f64; 3]], s: f64) -> f64 {
        let mut m = 0.0f64;
        for (i, ui) in u.iter_mut().enumerate() {
            for d in 0..3 {
                let k = self.sys.free[3 * i + d];
                if k != u32::MAX {
                    let v = s * self.rhs[(k as usize, 0)];
                    ui[d] += v;
                    m = m.max(v.abs());
                }
            }
        }
        m
    }

    /// The Newton correction: K(u) δ = −F(u) on the free DOFs by preconditioned conjugate
    /// gradients, the preconditioner the factorisation of a (possibly older) tangent, the
    /// products K(u) p by forward differences of F along p (one force pass each, no matrix).
    /// Expects F(u) in `self.f` and −F_free in `self.rhs`; leaves δ in `self.rhs` and F(u) in
    /// `self.f`. Stops at ‖r‖ ≤ [`FORCING`] ‖F‖, at negative curvature (pᵀKp ≤ 0: keeps the
    /// iterate, or the preconditioned residual at the first iteration) or after
    /// [`MAX_KRYLOV`] iterations. Returns the iterations taken.
    fn krylov_correction(&mut self, u: &[[f64; 3]], factor: &Factor) -> usize {
        // The scratch vectors, allocated once per run (taken out so that `self` stays free).
        let mut k = std::mem::take(&mut self.krylov);
        let n = self.sys.n;
        k.resize(n, u.len());
        k.f0.copy_from_slice(&self.f);
        for i in 0..n {
            k.r[i] = self.rhs[(i, 0)];
            k.x[i] = 0.0;
        }
        let bnorm = dot(&k.r, &k.r).sqrt();
        self.precondition(factor, &k.r, &mut k.z);
        k.p.copy_from_slice(&k.z);
        let mut rz = dot(&k.r, &k.z);
        let mut its = 0;
        while its < MAX_KRYLOV {
            its += 1;
            self.directional(u, &mut k);
            let pkp = dot(&k.p, &k.w);
            if !(pkp > 0.0) {
                if its == 1 {
                    k.x.copy_from_slice(&k.z);
                }
                break;
            }
            let alpha = rz / pkp;
            for i in 0..n {
                k.x[i] += alpha * k.p[i];
                k.r[i] -= alpha * k.w[i];
            }
            if dot(&k.r, &k.r).sqrt() <= FORCING * bnorm {
                break;
            }
            self.precondition(factor, &k.r, &mut k.z);
            let rz_new = dot(&k.r, &k.z);
            let beta = rz_new / rz;
            rz = rz_new;
            for i in 0..n {
                k.p[i] = k.z[i] + beta * k.p[i];
            }
        }
        for i in 0..n {
            self.rhs[(i, 0)] = k.x[i];
        }
        self.f.copy_from_slice(&k.f0);
        self.krylov = k;
        its
    }

    /// Whether a fresh preconditioner pays: the last correction needed more than
    /// [`KRYLOV_REFRESH`] conjugate-gradient iterations (with a fresh one they take one or two).
    fn refresh_pays(&self, krylov: usize) -> bool {
        krylov > KRYLOV_REFRESH
    }

    /// z = M⁻¹ r by the factorisation.
    fn precondition(&mut self, factor: &Factor, r: &[f64], z: &mut [f64]) {
        for (i, v) in r.iter().enumerate() {
            self.rhs[(i, 0)] = *v;
        }
        factor.solve(&mut self.rhs, &mut self.rhs32, &mut self.solve_mem);
        for (i, v) in z.iter_mut().enumerate() {
            *v = self.rhs[(i, 0)];
        }
    }

    /// w = K(u) p ≈ (F(u + h p) − F(u)) / h on the free DOFs (F(u) in `k.f0`). The force pass
    /// skips the corner check: the step h is 1e-7 of an element.
    fn directional(&mut self, u: &[[f64; 3]], k: &mut Krylov) {
        let pmax = k.p.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let h = if pmax > 0.0 { 1e-7 * self.length / pmax } else { 1.0 };
        k.up.copy_from_slice(u);
        for (i, ui) in k.up.iter_mut().enumerate() {
            for d in 0..3 {
                let f = self.sys.free[3 * i + d];
                if f != u32::MAX {
                    ui[d] += h * k.p[f as usize];
                }
            }
        }
        self.force_passes += 1;
        self.model.internal_forces_into(&k.up, &mut self.ws, &mut self.f);
        for (i, (f, g)) in self.f.iter().zip(&k.f0).enumerate() {
            for d in 0..3 {
                let j = self.sys.free[3 * i + d];
                if j != u32::MAX {
                    k.w[j as usize] = (f[d] - g[d]) / h;
                }
            }
        }
    }

    /// One increment from the converged `u` (load factor `from`) to `to`; on failure `u` is
    /// left in an arbitrary state (the caller restores it).
    fn increment(
        &mut self,
        u: &mut [[f64; 3]],
        prescribed: &[f64],
        from: f64,
        to: f64,
        tol: f64,
        params: &NewtonParams,
        iterations: &mut usize,
        previous: Option<(&[[f64; 3]], f64)>,
    ) -> std::result::Result<IncrementRecord, Failure> {
        let c = &self.model.constraints;
        let factorisations0 = self.factorisations;
        let mut factor = match self.factor.take() {
            Some(f) if !self.stale => f,
            _ => self.factorise(u).ok_or(Failure::Singular)?,
        };
        self.stale = false;
        let step = to - from;
        let dmax = prescribed.iter().fold(0.0f64, |m, v| m.max(v.abs())) * step;
        if let Some((last, last_step)) = previous.filter(|_| dmax > 0.0) {
            // Secant predictor: the previous increment's change, scaled to this step (it
            // follows a rotation, which the tangent predictor extrapolates along a straight line).
            let r = step / last_step;
            let base = u.to_vec();
            for (ui, a) in u.iter_mut().zip(last) {
                for d in 0..3 {
                    ui[d] += r * (ui[d] - a[d]);
                }
            }
            for k in 0..c.len() {
                u[c.node[k] as usize][c.dof[k] as usize] = to * prescribed[k];
            }
            if !self.forces(u).ok() {
                // Fall back to the tangent predictor from the converged state.
                u.copy_from_slice(&base);
                self.factor = Some(factor);
                return self.increment(u, prescribed, from, to, tol, params, iterations, None);
            }
        } else if dmax > 0.0 {
            // Tangent predictor: K_fp Δu_p by the directional difference of F along Δu_p.
            let h = 1e-6 * self.length / dmax;
            let mut up = u.to_vec();
            let mut um = u.to_vec();
            for k in 0..c.len() {
                let (i, d) = (c.node[k] as usize, c.dof[k] as usize);
                up[i][d] += h * step * prescribed[k];
                um[i][d] -= h * step * prescribed[k];
            }
            let cp = self.forces(&up);
            let fp = std::mem::take(&mut self.f);
            self.f = vec![[0.0; 3]; fp.len()];
            let cm = self.forces(&um);
            if !(cp.ok() && cm.ok()) {
                return Err(Failure::Element(if cp.ok() { cm } else { cp }));
            }
            for (fm, fp) in self.f.iter_mut().zip(&fp) {
                for d in 0..3 {
                    fm[d] = (fp[d] - fm[d]) / (2.0 * h);
                }
            }
            self.residual_rhs();
            factor.solve(&mut self.rhs, &mut self.rhs32, &mut self.solve_mem);
            for k in 0..c.len() {
                u[c.node[k] as usize][c.dof[k] as usize] = to * prescribed[k];
            }
            self.add_free(u, 1.0);
        }
        let mut check = self.forces(u);
        let mut prev = f64::INFINITY;
        let mut growth = 0usize;
        let mut its = 0usize;
        loop {
            if !check.ok() {
                return Err(Failure::Element(check));
            }
            self.residual_rhs();
            if its >= params.max_iterations {
                return Err(Failure::Iterations(prev));
            }
            let krylov = self.krylov_correction(u, &factor);
            self.krylov_iterations += krylov;
            its += 1;
            *iterations += 1;
            // Line search on inversion only: halve the correction while an element inverts.
            let mut s = 1.0;
            let mut norm = self.add_free(u, s);
            check = self.forces(u);
            let mut halvings = 0;
            while !check.ok() && halvings < LINE_SEARCH_HALVINGS {
                self.add_free(u, -0.5 * s);
                s *= 0.5;
                norm *= 0.5;
                halvings += 1;
                check = self.forces(u);
            }
            if !check.ok() {
                return Err(Failure::Element(check));
            }
            // No rate before the second correction of the increment: no estimate either.
            let q = if prev.is_finite() { norm / prev } else { f64::INFINITY };
            let estimate = if q < 1.0 { norm * q / (1.0 - q) } else { f64::INFINITY };
            if (estimate <= tol && s == 1.0) || norm <= 1e-3 * tol {
                // F at the accepted state is in self.f (the last force pass).
                let residual_end = self.residual_rhs();
                self.factor = Some(factor);
                self.stale = self.refresh_pays(krylov);
                return Ok(IncrementRecord {
                    load_factor: to,
                    iterations: its,
                    factorisations: self.factorisations - factorisations0,
                    error_estimate: estimate.min(norm),
                    residual: residual_end,
                });
            }
            if q >= 1.0 && prev.is_finite() {
                growth += 1;
                if growth >= 3 {
                    return Err(Failure::Diverged(norm));
                }
            } else {
                growth = 0;
            }
            if self.refresh_pays(krylov) || s < 1.0 {
                factor = self.factorise(u).ok_or(Failure::Singular)?;
            }
            prev = norm;
        }
    }
}

/// Whether the free-DOF tangent of `model` at `u` (any state, equilibrium or not) is positive
/// definite: the stability check [`run`] makes at its answer (`tangent_positive_definite`).
pub fn tangent_positive_definite(model: &Model, u: &[[f64; 3]]) -> bool {
    Solver::new(model).positive_definite(u)
}

/// What this solver cannot handle in `model`: contact, and blocks whose forces need a nodal
/// average (no element tangent). The case layer reports these when a case is loaded
/// (`case::limits`), [`run`] refuses them for models built otherwise.
pub fn unsupported(model: &Model) -> Vec<Diagnostic> {
    let mut out = Vec::new();
    if model.contact.is_some() {
        out.push(
            Diagnostic::new("solver.type = \"newton\" does not handle contact")
                .hint("use solver.type = \"dr\" for scenes with [contact]"),
        );
    }
    if model.mirror.is_some() {
        out.push(
            Diagnostic::new("solver.type = \"newton\" does not hold a mirror symmetry (solver.mirror_symmetry)")
                .hint("use solver.type = \"dr\""),
        );
    }
    if let Some(b) = model.blocks.iter().find(|b| b.nodal_average().is_some()) {
        out.push(
            Diagnostic::new(format!(
                "solver.type = \"newton\" needs element tangents, and element set '{}' ({}) averages its volumetric response over nodes",
                b.name(),
                b.formulation().name()
            ))
            .hint("use solver.type = \"dr\" for tet4_anp, tet4_ianp and tet4_vanp, or tet4 / hex8_full with Newton"),
        );
    }
    out
}

/// Solve the model's static equilibrium under its prescribed displacements (at the end of their
/// curves). Errors: contact or nodal averaging (not supported), or a load path that fails after
/// `max_halvings` halvings of an increment (with a diagnosis naming the element and the fix).
pub fn run(model: &Model, params: &NewtonParams, mut progress: Option<Progress>) -> Result<NewtonResult> {
    if let Some(d) = unsupported(model).into_iter().next() {
        return Err(Error::one(d));
    }
    let t0 = Instant::now();
    let par = rayon::current_num_threads();
    faer::set_global_parallelism(if par > 1 { faer::Par::rayon(par) } else { faer::Par::Seq });
    let nn = model.num_nodes();
    let c = &model.constraints;
    // The prescribed values at the end of their curves.
    let prescribed: Vec<f64> = (0..c.len()).map(|k| c.value[k] * c.curve[k].value(f64::MAX)).collect();
    let mut s = Solver::new(model);
    let mut u = vec![[0.0; 3]; nn];
    let dl0 = 1.0 / params.increments.max(1) as f64;
    let (mut lam, mut level, mut streak, mut cutbacks, mut iterations) = (0.0f64, 0usize, 0usize, 0usize, 0usize);
    let mut records = Vec::new();
    let (mut before, mut last_step): (Option<Vec<[f64; 3]>>, f64) = (None, 0.0);
    while lam < 1.0 {
        let dl = dl0 / (1u64 << level) as f64;
        let mut to = (lam + dl).min(1.0);
        if 1.0 - to < 1e-9 {
            to = 1.0;
        }
        let tol = if to == 1.0 { params.tolerance } else { 100.0 * params.tolerance };
        let saved = u.clone();
        let previous = before.as_deref().map(|b| (b, last_step));
        let result = s.increment(&mut u, &prescribed, lam, to, tol, params, &mut iterations, previous);
        match result {
            Ok(rec) => {
                // The previous increment's start state, for the next secant predictor.
                before = Some(saved);
                last_step = to - lam;
                records.push(rec);
                lam = to;
                streak += 1;
                if level > 0 && streak >= 2 {
                    level -= 1;
                    streak = 0;
                }
                if let Some(p) = progress.as_mut() {
                    p(lam, &format!("load factor {lam:.4}: {} Newton iterations", rec.iterations));
                }
            }
            Err(why) => {
                s.stale = true;
                u = saved;
                level += 1;
                streak = 0;
                cutbacks += 1;
                if level > params.max_halvings {
                    return Err(Error::one(diagnose(model, &why, lam, to, params)));
                }
            }
        }
    }
    // Final state: forces, reactions and the stability check.
    let check = s.forces(&u);
    if !check.ok() {
        return Err(Error::one(diagnose(model, &Failure::Element(check), lam, lam, params)));
    }
    let residual = s.residual_rhs();
    let tangent_positive_definite = s.positive_definite(&u);
    let f_int = std::mem::take(&mut s.f);
    let reactions = model.reactions(&f_int);
    let reaction_scale = reactions.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    let last = records.last().copied();
    Ok(NewtonResult {
        status: Status::Converged,
        u,
        f_int,
        reactions,
        iterations,
        factorisations: s.factorisations,
        ldlt_factorisations: s.ldlt_factorisations,
        lu_factorisations: s.lu_factorisations,
        force_passes: s.force_passes,
        krylov_iterations: s.krylov_iterations,
        cutbacks,
        error_estimate: last.map_or(0.0, |r| r.error_estimate),
        increments: records,
        residual,
        reaction_scale,
        tangent_positive_definite,
        free_dofs: s.sys.n,
        matrix_nonzeros: s.sys.row_idx.len(),
        wall_seconds: t0.elapsed().as_secs_f64(),
        assembly_seconds: s.assembly_seconds,
        factorisation_seconds: s.factorisation_seconds,
    })
}

/// Mean V0^(1/3) over the model's elements [m].
fn mean_element_size(model: &Model) -> f64 {
    let (sum, n) = model.blocks.iter().fold((0.0, 0usize), |(s, n), b| {
        (s + (0..b.len()).map(|e| b.element_volume(e).cbrt()).sum::<f64>(), n + b.len())
    });
    sum / n.max(1) as f64
}

fn diagnose(model: &Model, why: &Failure, from: f64, to: f64, params: &NewtonParams) -> Diagnostic {
    let what = match why {
        Failure::Element(c) if !c.finite => format!("a non-finite force in {}", model.element_label(c.element)),
        Failure::Element(c) => format!("{} inverted (J = {:.3e})", model.element_label(c.element), c.min_j),
        Failure::Singular => "the tangent stiffness is singular (a free rigid-body or zero-energy mode: check the boundary conditions, or hourglass control off)".into(),
        Failure::Diverged(d) => format!("the corrections grew three times in a row (last {d:.3e} m)"),
        Failure::Iterations(d) => format!("no convergence in {} iterations (last correction {d:.3e} m)", params.max_iterations),
    };
    Diagnostic::new(format!(
        "Newton stopped at load factor {from:.6} after {} halvings of the increment to {to:.6}: {what}",
        params.max_halvings
    ))
    .hint(format!(
        "raise solver.increments (now {}) to {}; if it still stops at the same load factor, the scene is past a limit point or the mesh too coarse where the element inverts: use solver.type = \"dr\"",
        params.increments,
        4 * params.increments.max(1)
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The finite-difference element tangent against the directional difference of the
    /// assembled forces: K v = (F(u + h v) − F(u − h v)) / 2h for a random v on a deformed
    /// hex8_full block.
    #[test]
    fn the_assembled_tangent_is_the_derivative_of_the_forces() {
        let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../cases/extreme/case.toml");
        let text =
            std::fs::read_to_string(&path).unwrap().replace("formulation = \"hex8_ui\"", "formulation = \"hex8_full\"");
        let model = crate::case::load_str(&text, &path, None).unwrap().model;
        let sys = System::new(&model);
        let nn = model.num_nodes();
        let u: Vec<[f64; 3]> = (0..nn)
            .map(|i| {
                let x = model.nodes[i];
                [0.05 * x[1] * x[2], -0.04 * x[0] + 0.02 * x[2] * x[2], 0.03 * x[0] * x[1]]
            })
            .collect();
        let mut values = vec![0.0; sys.row_idx.len()];
        assert!(sys.assemble(&model, &u, &mut values, &mut Vec::new()));
        let v: Vec<[f64; 3]> = (0..nn)
            .map(|i| {
                let mut r = [0.0; 3];
                for d in 0..3 {
                    if sys.free[3 * i + d] != u32::MAX {
                        r[d] = ((i * 7 + d * 3) % 11) as f64 / 11.0 - 0.45;
                    }
                }
                r
            })
            .collect();
        // K v from the matrix.
        let mut kv = vec![0.0; sys.n];
        for col in 0..sys.n {
            let (i, d) = (0..3 * nn).find(|&g| sys.free[g] == col as u32).map(|g| (g / 3, g % 3)).unwrap();
            for p in sys.col_ptr[col]..sys.col_ptr[col + 1] {
                kv[sys.row_idx[p]] += values[p] * v[i][d];
            }
        }
        let h = 1e-6;
        let mut ws = model.workspace();
        let (mut fp, mut fm) = (vec![[0.0; 3]; nn], vec![[0.0; 3]; nn]);
        let up: Vec<[f64; 3]> =
            u.iter().zip(&v).map(|(a, b)| [a[0] + h * b[0], a[1] + h * b[1], a[2] + h * b[2]]).collect();
        let um: Vec<[f64; 3]> =
            u.iter().zip(&v).map(|(a, b)| [a[0] - h * b[0], a[1] - h * b[1], a[2] - h * b[2]]).collect();
        model.internal_forces_into(&up, &mut ws, &mut fp);
        model.internal_forces_into(&um, &mut ws, &mut fm);
        let (mut err, mut scale) = (0.0f64, 0.0f64);
        for i in 0..nn {
            for d in 0..3 {
                let k = sys.free[3 * i + d];
                if k != u32::MAX {
                    let fd = (fp[i][d] - fm[i][d]) / (2.0 * h);
                    err = err.max((fd - kv[k as usize]).abs());
                    scale = scale.max(fd.abs());
                }
            }
        }
        assert!(scale > 0.0);
        assert!(err < 1e-6 * scale, "tangent off by {err:e} against {scale:e}");
    }
}
