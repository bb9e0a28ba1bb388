//! Frictionless contact of a deformable body's surface nodes (slaves) with a rigid triangulated
//! surface (master), docs/algorithms.md §5.
//!
//! **Pre-analysis (once).** [`MasterSurface`] checks topology and orientation and computes the
//! face normals and the edge and vertex pseudo-normals. Per master vertex v the candidate faces
//! are its own faces plus the *extras*: every other face within a radius ρ of v, sorted by their
//! distance from v (CSR, own faces first at distance 0). Why ρ suffices: let a slave node P lie
//! within δ of the surface, C be its closest master vertex and q its closest surface point, on
//! face f. A point of f is never farther than R ≤ L/√3 from a vertex of f (L the longest edge),
//! so |P − C| ≤ δ + R and |C − q| ≤ |C − P| + |P − q| ≤ 2δ + R; with δ = L and ρ = 2δ + L/√3 the
//! face f is among C's candidates. In a concave region f need not touch C (the bowl test), which
//! is what the extras are for. Slave nodes farther than δ = L from the master get the closest
//! point among the candidates (exact unless the master curves back within a few L; they are
//! far from contact in any case). δ = L/2 here, so ρ = (1 + 1/√3) L.
//!
//! **Skipping far nodes.** After a search that finds a node on the allowed side, the node gets
//! a safe distance, a lower bound of its distance to the master ([`Contact::safe_distance`]); as
//! long as it stays within that distance of where it was searched it cannot have crossed the
//! master, and it is not searched again. Exact, and it makes the nodes away from the skull
//! (most of them, most of the time) nearly free.
//!
//! **Search (each step).** Closest master vertex C by the uniform bucket grid ([`grid`]); then
//! the closest point over C's candidates, skipping (and, the list being sorted, stopping at)
//! any face whose distance from C exceeds |P − C| + (best distance so far): such a face cannot
//! hold a closer point. Point–triangle closest points distinguish the face, edge and vertex
//! regions; the side is the sign of (P − q)·n with n the pseudo-normal of that region.
//!
//! **Enforcement.** `side = "inside"`: the body lies inside the closed master, a slave node
//! outside it penetrates; `side = "outside"`: the body lies outside (on the normals' side of an
//! open surface), a node inside or behind it penetrates. A penetrating node is moved to q: the
//! normal correction of frictionless contact, tangential motion untouched. It is applied right
//! after the displacement update (and the prescribed displacements) of every TLED step or DR
//! iteration, before the next force evaluation. Slave nodes with all three DOFs prescribed are
//! left to their boundary condition (they are not slaves); on a node with some DOFs prescribed
//! (a roller on a symmetry plane) only the free DOFs are corrected, which is exact when the
//! prescribed directions are tangential to the master (a symmetry plane across it). The per-node work is independent, so it runs
//! in parallel over chunks of slave nodes; results are applied in slave order (deterministic).

pub mod geometry;
pub mod grid;
pub mod surface;

use rayon::prelude::*;

use geometry::{closest_point_triangle, dist2, dot, sub, Feature};
pub use grid::BucketGrid;
pub use surface::MasterSurface;

/// Which side of the master the body is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Inside the closed master (a brain in its skull).
    Inside,
    /// Outside the master / on the side its normals point to (an indenter, a plane).
    Outside,
}

impl Side {
    pub fn name(self) -> &'static str {
        match self {
            Side::Inside => "inside",
            Side::Outside => "outside",
        }
    }
}

/// Where the master surface came from (for mesh.json and the summary).
#[derive(Debug, Clone, PartialEq)]
pub enum MasterSource {
    Ellipsoid {
        center: [f64; 3],
        semi_axes: [f64; 3],
        divisions: usize,
    },
    Stl {
        file: std::path::PathBuf,
    },
    Mesh {
        file: std::path::PathBuf,
    },
    /// Built in code (tests).
    Given,
}

/// The contact definition, pre-analysed: immutable during a run.
#[derive(Debug, Clone)]
pub struct Contact {
    pub master: MasterSurface,
    pub source: MasterSource,
    pub side: Side,
    /// Residual penetration allowed after correction [m] (checks and reports).
    pub tolerance: f64,
    /// The case allows an open master (`open = true`; default: whether the master is open).
    pub open: bool,
    /// Slave nodes may start beyond the tolerance on the wrong side (the first step snaps them
    /// onto the master); otherwise that start is an input error.
    pub resolve_initial_penetration: bool,
    /// Name of the slave node set.
    pub slave_set: String,
    /// Slave nodes (sorted; nodes with all DOFs prescribed removed).
    pub slaves: Vec<u32>,
    /// Per slave, 1 for each free DOF (the correction is applied to these only).
    pub slave_free: Vec<[bool; 3]>,
    /// Slave-set nodes left out because all their DOFs are prescribed.
    pub excluded: usize,
    /// The search structures, built on first use (loading and checking a case stays cheap).
    prepared: std::sync::OnceLock<Prepared>,
    /// Largest chord error of a generated ellipsoid, computed on first use.
    chord: std::sync::OnceLock<f64>,
    /// δ: nodes within this distance of the master get the exact closest point [m].
    pub exact_depth: f64,
    /// Check every step, after the correction, that no slave node penetrates (by testing every
    /// face for masters of up to 5000 triangles, else by the search): for tests; off in runs.
    pub verify: bool,
}

/// The bucket grid, the face bins of the candidate search, and the candidates per master
/// vertex (distance from the vertex and face, sorted), each list built the first time the
/// vertex is the closest one to a searched point: a run asks for the few master vertices near
/// its slave nodes, and a fine master (the skull: 24,578 vertices) costs its pre-analysis only
/// where it is used.
#[derive(Debug, Clone)]
struct Prepared {
    grid: BucketGrid,
    bins: FaceBins,
    cand: Vec<std::sync::OnceLock<Candidates>>,
}

/// One master vertex's candidate faces: (distance from the vertex, face), sorted.
type Candidates = Box<[(f64, u32)]>;

/// Result of the search for one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Closest point found on the master.
    pub point: [f64; 3],
    /// Distance to it [m].
    pub distance: f64,
    /// Face it lies on, and the region.
    pub face: usize,
    pub feature: Feature,
    /// The point is on the body's forbidden side (penetrating).
    pub penetrating: bool,
    /// Distance to the closest master vertex [m].
    pub vertex_distance: f64,
}

/// What [`Contact::initial_penetration`] finds: the slave nodes penetrating beyond the tolerance
/// before the first step, and the deepest of them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialPenetration {
    /// How many slave nodes penetrate by more than the tolerance.
    pub nodes: usize,
    /// The deepest: its mesh node index, penetration [m] and position [m].
    pub node: usize,
    pub depth: f64,
    pub position: [f64; 3],
}

/// Per-step outcome of [`Contact::enforce`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepContact {
    /// Slave nodes moved back onto the master this step.
    pub corrected: usize,
    /// Largest penetration before correction [m].
    pub max_penetration: f64,
}

/// Scratch of a run (allocated once), and the per-run statistics.
#[derive(Debug, Clone)]
pub struct ContactState {
    /// Per slave: the search cache and this step's result.
    result: Vec<SlaveState>,
    /// Per mesh node: 1 when corrected in the latest step.
    pub flags: Vec<u8>,
    pub steps: usize,
    pub max_corrected: usize,
    pub max_corrected_step: usize,
    pub max_penetration: f64,
    pub max_penetration_step: usize,
    pub last: StepContact,
    pub seconds: f64,
    /// With [`Contact::verify`]: the largest penetration found after a correction, any step.
    pub max_residual: f64,
}

/// Per slave node: where it was last searched and how far it may move from there without
/// possibly crossing the master (a lower bound of its distance to the master then; 0: search
/// every step), and this step's corrected position and penetration (0: none).
#[derive(Debug, Clone, Copy, Default)]
struct SlaveState {
    p_ref: [f64; 3],
    safe2: f64,
    q: [f64; 3],
    pen: f64,
}

/// Slave nodes per parallel work item.
const SLAVE_CHUNK: usize = 256;

impl Contact {
    /// Pre-analyse a master for the given slave nodes (`prescribed[n][d]`: DOF d of node n is
    /// prescribed; nodes with all three prescribed are left out; missing entries are free).
    pub fn new(
        master: MasterSurface,
        source: MasterSource,
        side: Side,
        tolerance: f64,
        slave_set: &str,
        slave_nodes: &[usize],
        prescribed: &[[bool; 3]],
    ) -> Self {
        let fixed = |n: usize| prescribed.get(n).copied().unwrap_or([false; 3]);
        let mut nodes: Vec<usize> = slave_nodes.to_vec();
        nodes.sort_unstable();
        nodes.dedup();
        let slaves: Vec<u32> = nodes.iter().filter(|&&n| !fixed(n).iter().all(|&b| b)).map(|&n| n as u32).collect();
        let slave_free = slaves.iter().map(|&n| fixed(n as usize).map(|b| !b)).collect();
        let excluded = nodes.len() - slaves.len();
        let exact_depth = 0.5 * master.max_edge;
        Contact {
            open: !master.closed,
            resolve_initial_penetration: false,
            master,
            source,
            side,
            tolerance,
            slave_set: slave_set.to_string(),
            slaves,
            slave_free,
            excluded,
            prepared: std::sync::OnceLock::new(),
            chord: std::sync::OnceLock::new(),
            exact_depth,
            verify: false,
        }
    }

    fn prep(&self) -> &Prepared {
        self.prepared.get_or_init(|| {
            let m = &self.master;
            let grid = BucketGrid::new(&m.vertices, m.mean_edge);
            let radius = 2.0 * self.exact_depth + m.max_edge / 3f64.sqrt();
            let bins = FaceBins::new(m, radius);
            Prepared { grid, bins, cand: (0..m.vertices.len()).map(|_| std::sync::OnceLock::new()).collect() }
        })
    }

    /// The candidate list of master vertex v (built on first use).
    #[inline]
    fn cand<'a>(&'a self, pr: &'a Prepared, v: usize) -> &'a [(f64, u32)] {
        pr.cand[v].get_or_init(|| pr.bins.candidates(&self.master, v))
    }

    /// Build the search structures now (else on first use).
    pub fn prepare(&self) {
        self.prep();
    }

    /// Largest distance between a generated ellipsoid master and the analytic ellipsoid [m]
    /// ([`surface::ellipsoid_chord_error`]); None for other masters.
    pub fn max_chord_error(&self) -> Option<f64> {
        match self.source {
            MasterSource::Ellipsoid { center, semi_axes, .. } => Some(*self.chord.get_or_init(|| {
                let t: Vec<[usize; 3]> = self.master.triangles.iter().map(|t| t.map(|v| v as usize)).collect();
                surface::ellipsoid_chord_error(&self.master.vertices, &t, center, semi_axes)
            })),
            _ => None,
        }
    }

    /// Candidate faces of master vertex v: (face, distance from v), sorted.
    pub fn candidates_of(&self, v: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        self.cand(self.prep(), v).iter().map(|&(d, f)| (f as usize, d))
    }

    /// Number of own faces of v (the first entries of its candidate list).
    pub fn own_face_count(&self, v: usize) -> usize {
        self.candidates_of(v).take_while(|&(_, d)| d == 0.0).count()
    }

    /// Master vertices whose candidate list has been built, and their total entries (own +
    /// extras).
    pub fn candidate_lists(&self) -> (usize, usize) {
        let lists = self.prep().cand.iter().filter_map(|c| c.get());
        lists.fold((0, 0), |(n, e), l| (n + 1, e + l.len()))
    }

    /// Closest master vertex to `p` and the distance.
    pub fn nearest_vertex(&self, p: [f64; 3]) -> (usize, f64) {
        let (v, d2) = self.prep().grid.nearest(p);
        (v, d2.sqrt())
    }

    #[inline]
    fn test_face(&self, p: [f64; 3], f: usize, best: &mut ([f64; 3], f64, usize, Feature)) {
        let t = self.master.triangles[f];
        let v = &self.master.vertices;
        let (q, feat) = closest_point_triangle(p, v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]);
        let d2 = dist2(p, q);
        if d2 < best.1 {
            *best = (q, d2, f, feat);
        }
    }

    /// The search for one point (module docs): closest point on the master among the closest
    /// vertex's candidates, and whether it penetrates.
    #[inline]
    pub fn project(&self, p: [f64; 3]) -> Projection {
        let pr = self.prep();
        let (c, dc2) = pr.grid.nearest(p);
        let dc = dc2.sqrt();
        self.project_from(pr, p, c, dc)
    }

    #[inline]
    fn project_from(&self, pr: &Prepared, p: [f64; 3], c: usize, dc: f64) -> Projection {
        let mut best = ([0.0; 3], f64::INFINITY, usize::MAX, Feature::Face);
        for &(df, f) in self.cand(pr, c) {
            // A face at distance df from C holds no point closer to p than df − dc.
            if df > dc + best.1.sqrt() {
                break;
            }
            self.test_face(p, f as usize, &mut best);
        }
        self.finish(p, best, dc)
    }

    /// The same by testing every face (tests and checks).
    pub fn project_brute_force(&self, p: [f64; 3]) -> Projection {
        let mut best = ([0.0; 3], f64::INFINITY, usize::MAX, Feature::Face);
        for f in 0..self.master.triangles.len() {
            self.test_face(p, f, &mut best);
        }
        let dc = self.prep().grid.nearest(p).1.sqrt();
        self.finish(p, best, dc)
    }

    /// A lower bound of the distance from a non-penetrating point to the master: the distance
    /// found if within δ (then exact, module docs), else max(δ, |P − C| − L/√3).
    #[inline]
    pub fn safe_distance(&self, pr: &Projection) -> f64 {
        if pr.distance <= self.exact_depth {
            pr.distance
        } else {
            self.exact_depth.max(pr.vertex_distance - self.master.max_edge / 3f64.sqrt())
        }
    }

    #[inline]
    fn finish(&self, p: [f64; 3], best: ([f64; 3], f64, usize, Feature), dc: f64) -> Projection {
        let (q, d2, f, feat) = best;
        let n = match feat {
            Feature::Face => self.master.face_normals[f],
            Feature::Edge(k) => self.master.edge_normals[f][k as usize],
            Feature::Vertex(k) => self.master.vertex_normals[self.master.triangles[f][k as usize] as usize],
        };
        let s = dot(sub(p, q), n);
        let penetrating = d2 > 0.0
            && match self.side {
                Side::Inside => s > 0.0,
                Side::Outside => s < 0.0,
            };
        Projection { point: q, distance: d2.sqrt(), face: f, feature: feat, penetrating, vertex_distance: dc }
    }

    /// Signed gap of a point: distance to the master, negative when penetrating.
    pub fn gap(&self, p: [f64; 3]) -> f64 {
        let pr = self.project(p);
        if pr.penetrating {
            -pr.distance
        } else {
            pr.distance
        }
    }

    /// Scratch for a run (builds the search structures if not yet built).
    pub fn state(&self, num_nodes: usize) -> ContactState {
        self.prepare();
        ContactState {
            result: vec![SlaveState::default(); self.slaves.len()],
            flags: vec![0; num_nodes],
            steps: 0,
            max_corrected: 0,
            max_corrected_step: 0,
            max_penetration: 0.0,
            max_penetration_step: 0,
            last: StepContact::default(),
            seconds: 0.0,
            max_residual: 0.0,
        }
    }

    /// Move every penetrating slave node onto the master (current position x0 + u), record the
    /// step's statistics in `state`. Allocation-free.
    pub fn enforce(&self, state: &mut ContactState, x0: &[[f64; 3]], u: &mut [[f64; 3]]) -> StepContact {
        let t0 = std::time::Instant::now();
        let slaves = &self.slaves;
        let uu: &[[f64; 3]] = u;
        // A node that moved less than its safe distance since its last search cannot have
        // crossed the master: not searched (most nodes far from the master, most steps).
        let body = |c: usize, out: &mut [SlaveState]| {
            let first = c * SLAVE_CHUNK;
            for (k, o) in out.iter_mut().enumerate() {
                let n = slaves[first + k] as usize;
                let p = [x0[n][0] + uu[n][0], x0[n][1] + uu[n][1], x0[n][2] + uu[n][2]];
                o.pen = 0.0;
                if dist2(p, o.p_ref) < o.safe2 {
                    continue;
                }
                let pr = self.project(p);
                if pr.penetrating {
                    o.q = pr.point;
                    o.pen = pr.distance;
                    o.safe2 = 0.0;
                } else {
                    // 1e-9 relative margin against round-off in the distances.
                    let safe = self.safe_distance(&pr) * (1.0 - 1e-9);
                    o.p_ref = p;
                    o.safe2 = safe * safe;
                }
            }
        };
        if rayon::current_num_threads() == 1 || slaves.len() <= SLAVE_CHUNK {
            for (c, out) in state.result.chunks_mut(SLAVE_CHUNK).enumerate() {
                body(c, out);
            }
        } else {
            state.result.par_chunks_mut(SLAVE_CHUNK).enumerate().for_each(|(c, out)| body(c, out));
        }
        let mut step = StepContact::default();
        for (k, r) in state.result.iter().enumerate() {
            let (q, pen) = (r.q, r.pen);
            let n = slaves[k] as usize;
            if pen > 0.0 {
                let free = self.slave_free[k];
                for d in 0..3 {
                    if free[d] {
                        u[n][d] = q[d] - x0[n][d];
                    }
                }
                step.corrected += 1;
                step.max_penetration = step.max_penetration.max(pen);
                state.flags[n] = 1;
            } else {
                state.flags[n] = 0;
            }
        }
        if self.verify {
            for &n in slaves {
                let n = n as usize;
                let p = [x0[n][0] + u[n][0], x0[n][1] + u[n][1], x0[n][2] + u[n][2]];
                let pr =
                    if self.master.triangles.len() <= 5000 { self.project_brute_force(p) } else { self.project(p) };
                if pr.penetrating {
                    state.max_residual = state.max_residual.max(pr.distance);
                }
            }
        }
        if step.corrected > state.max_corrected {
            state.max_corrected = step.corrected;
            state.max_corrected_step = state.steps;
        }
        if step.max_penetration > state.max_penetration {
            state.max_penetration = step.max_penetration;
            state.max_penetration_step = state.steps;
        }
        state.steps += 1;
        state.last = step;
        state.seconds += t0.elapsed().as_secs_f64();
        step
    }

    /// The slave nodes penetrating the master by more than `tolerance` in the reference
    /// configuration `x0` (before any step): how many, and the deepest (node, penetration [m],
    /// position). None if none does. Nothing would be corrected gently: the first step would
    /// snap every such node onto the master.
    pub fn initial_penetration(&self, x0: &[[f64; 3]]) -> Option<InitialPenetration> {
        let mut worst: Option<InitialPenetration> = None;
        let mut count = 0;
        for &n in &self.slaves {
            let p = x0[n as usize];
            let pr = self.project(p);
            if pr.penetrating && pr.distance > self.tolerance {
                count += 1;
                if worst.is_none_or(|w| pr.distance > w.depth) {
                    worst = Some(InitialPenetration { nodes: 0, node: n as usize, depth: pr.distance, position: p });
                }
            }
        }
        worst.map(|w| InitialPenetration { nodes: count, ..w })
    }

    /// The contact settings, for messages of runs that stopped with contact: "contact: slave
    /// set 'S', side = inside, master ..., tolerance ...".
    pub fn describe(&self) -> String {
        let master = match &self.source {
            MasterSource::Ellipsoid { center, semi_axes, divisions } => {
                format!("ellipsoid centre {center:?} semi-axes {semi_axes:?} m ({divisions} divisions)")
            }
            MasterSource::Stl { file } => format!("STL {}", file.display()),
            MasterSource::Mesh { file } => format!("boundary of {}", file.display()),
            MasterSource::Given => "given surface".to_string(),
        };
        format!(
            "contact: slave set '{}' ({} nodes), side = \"{}\", master {} ({} triangles, {}), tolerance {:e} m",
            self.slave_set,
            self.slaves.len(),
            self.side.name(),
            master,
            self.master.triangles.len(),
            if self.master.closed { "closed" } else { "open" },
            self.tolerance
        )
    }

    /// Largest penetration of the slave nodes at the displacement u (0 if none) and how many
    /// nodes lie within `tolerance` of the master (touching).
    pub fn check(&self, x0: &[[f64; 3]], u: &[[f64; 3]]) -> (f64, usize) {
        let (mut worst, mut touching) = (0.0f64, 0usize);
        for &n in &self.slaves {
            let n = n as usize;
            let p = [x0[n][0] + u[n][0], x0[n][1] + u[n][1], x0[n][2] + u[n][2]];
            let pr = self.project(p);
            if pr.penetrating {
                worst = worst.max(pr.distance);
            }
            if pr.penetrating || pr.distance <= self.tolerance {
                touching += 1;
            }
        }
        (worst, touching)
    }
}

/// The faces binned into a uniform grid by their bounding boxes, for the candidate lists'
/// range queries (module docs): own faces (distance 0), then every other face within `radius`
/// of the vertex, sorted by distance then face index.
#[derive(Debug, Clone)]
struct FaceBins {
    radius: f64,
    lo: [f64; 3],
    h: f64,
    dims: [usize; 3],
    /// Face indices per bin (CSR over the bins).
    offsets: Vec<u32>,
    faces: Vec<u32>,
    /// Per face: the first bin its box spans, and its bounding sphere (centroid, largest
    /// centroid–vertex distance).
    first: Vec<[u32; 3]>,
    spheres: Vec<([f64; 3], f64)>,
}

impl FaceBins {
    fn new(m: &MasterSurface, radius: f64) -> Self {
        let (lo, hi) = crate::mesh::bounds(&m.vertices);
        let ext: [f64; 3] = std::array::from_fn(|d| hi[d] - lo[d]);
        let diag = (ext[0] * ext[0] + ext[1] * ext[1] + ext[2] * ext[2]).sqrt().max(1e-300);
        let mut h = radius.max(m.mean_edge).max(1e-9 * diag);
        while (0..3).map(|d| (ext[d] / h).floor() + 1.0).product::<f64>() > 4e6 {
            h *= 1.5;
        }
        let dims: [usize; 3] = std::array::from_fn(|d| (ext[d] / h).floor() as usize + 1);
        let mut bins = FaceBins {
            radius,
            lo,
            h,
            dims,
            offsets: Vec::new(),
            faces: Vec::new(),
            first: Vec::with_capacity(m.triangles.len()),
            spheres: Vec::with_capacity(m.triangles.len()),
        };
        // Per face, the bins its box spans: [first, last] in each direction.
        let mut spans = Vec::with_capacity(m.triangles.len());
        for t in &m.triangles {
            let v = t.map(|i| m.vertices[i as usize]);
            let (a, b) = crate::mesh::bounds(&v);
            let centroid: [f64; 3] = std::array::from_fn(|d| (v[0][d] + v[1][d] + v[2][d]) / 3.0);
            let r = v.iter().map(|&x| dist2(x, centroid)).fold(0.0f64, f64::max).sqrt();
            let span: ([usize; 3], [usize; 3]) =
                (std::array::from_fn(|d| bins.cell(a[d], d)), std::array::from_fn(|d| bins.cell(b[d], d)));
            bins.first.push(span.0.map(|x| x as u32));
            bins.spheres.push((centroid, r));
            spans.push(span);
        }
        let bins_of = |(a, b): ([usize; 3], [usize; 3])| {
            (a[2]..=b[2]).flat_map(move |k| {
                (a[1]..=b[1]).flat_map(move |j| (a[0]..=b[0]).map(move |i| i + dims[0] * (j + dims[1] * k)))
            })
        };
        // Counting sort of the (bin, face) pairs into CSR.
        let ncell = dims[0] * dims[1] * dims[2];
        let mut offsets = vec![0u32; ncell + 1];
        for &span in &spans {
            for c in bins_of(span) {
                offsets[c + 1] += 1;
            }
        }
        for c in 0..ncell {
            offsets[c + 1] += offsets[c];
        }
        let mut faces = vec![0u32; offsets[ncell] as usize];
        let mut fill = offsets.clone();
        for (f, &span) in spans.iter().enumerate() {
            for c in bins_of(span) {
                faces[fill[c] as usize] = f as u32;
                fill[c] += 1;
            }
        }
        bins.offsets = offsets;
        bins.faces = faces;
        bins
    }

    #[inline]
    fn cell(&self, x: f64, d: usize) -> usize {
        (((x - self.lo[d]) / self.h).floor().max(0.0) as usize).min(self.dims[d] - 1)
    }

    /// The candidate list of master vertex v.
    fn candidates(&self, m: &MasterSurface, v: usize) -> Candidates {
        let (p, radius, dims) = (m.vertices[v], self.radius, self.dims);
        let q0: [usize; 3] = std::array::from_fn(|d| self.cell(p[d] - radius, d));
        let q1: [usize; 3] = std::array::from_fn(|d| self.cell(p[d] + radius, d));
        let mut list: Vec<(f64, u32)> = Vec::new();
        for k in q0[2]..=q1[2] {
            for j in q0[1]..=q1[1] {
                for i in q0[0]..=q1[0] {
                    let b = i + dims[0] * (j + dims[1] * k);
                    for &f in &self.faces[self.offsets[b] as usize..self.offsets[b + 1] as usize] {
                        // A face spanning several of the visited bins is taken in the first of
                        // them only (the first bin of the overlap of its box and the query's),
                        // so every face is tested once.
                        let a = self.first[f as usize];
                        if [i, j, k] != std::array::from_fn(|d| (a[d] as usize).max(q0[d])) {
                            continue;
                        }
                        let t = m.triangles[f as usize];
                        let d = if t.contains(&(v as u32)) {
                            0.0
                        } else {
                            // A face whose bounding sphere lies beyond `radius` cannot come within
                            // it: skipped before the exact point–triangle distance.
                            let (c, r) = self.spheres[f as usize];
                            if dist2(p, c) > (radius + r) * (radius + r) {
                                continue;
                            }
                            let v = &m.vertices;
                            let (q, _) =
                                closest_point_triangle(p, v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]);
                            // A face through v at round-off distance still sorts after the own faces.
                            dist2(p, q).sqrt().max(f64::MIN_POSITIVE)
                        };
                        if d <= radius {
                            list.push((d, f));
                        }
                    }
                }
            }
        }
        list.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        list.into_boxed_slice()
    }
}

/// What a run reports about contact (summary.json `contact`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ContactReport {
    pub slave_set: String,
    pub side: &'static str,
    /// Slave nodes searched each step, and the set's nodes left out (prescribed).
    pub slave_nodes: usize,
    pub excluded_prescribed: usize,
    pub master_triangles: usize,
    pub master_vertices: usize,
    /// Master vertices whose candidate list was built (the closest vertex to some searched
    /// point: lists are built on first use), and their candidate faces (own + pre-analysed
    /// extras), mean.
    pub candidate_lists: usize,
    pub mean_candidates: f64,
    /// Nodes corrected in the last step, and the most in any step (and which step).
    pub nodes_in_contact_final: usize,
    pub nodes_in_contact_max: usize,
    pub nodes_in_contact_max_step: usize,
    /// Nodes penetrating or within `tolerance` of the master in the final state.
    pub nodes_touching_final: usize,
    /// Largest penetration before correction over the run [m] (and its step).
    pub max_penetration: f64,
    pub max_penetration_step: usize,
    /// Largest penetration left in the final state (must not exceed `tolerance`) [m].
    pub final_residual_penetration: f64,
    pub tolerance: f64,
    /// Wall time in the contact search and correction [s], and its share of the loop time.
    pub seconds: f64,
    pub share_of_step_time: f64,
    pub steps: usize,
    /// Only with [`Contact::verify`] (tests): the largest penetration left after any step's
    /// correction [m].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_residual_penetration_verified: Option<f64>,
    #[serde(skip)]
    pub flags: Vec<u8>,
}

impl ContactReport {
    /// One line for the command line.
    pub fn summary_line(&self) -> String {
        format!(
            "contact: {} of {} slave nodes in contact at the end (at most {}), max penetration before correction {:.4} mm, residual {:.1e} m, {:.1} % of the step time",
            self.nodes_in_contact_final,
            self.slave_nodes,
            self.nodes_in_contact_max,
            self.max_penetration * 1e3,
            self.final_residual_penetration,
            100.0 * self.share_of_step_time
        )
    }
}

impl ContactState {
    /// The run's report: statistics, plus the final-state check at displacement `u`.
    pub fn report(&self, c: &Contact, x0: &[[f64; 3]], u: &[[f64; 3]], loop_seconds: f64) -> ContactReport {
        let (residual, touching) = c.check(x0, u);
        let (lists, entries) = c.candidate_lists();
        ContactReport {
            slave_set: c.slave_set.clone(),
            side: c.side.name(),
            slave_nodes: c.slaves.len(),
            excluded_prescribed: c.excluded,
            master_triangles: c.master.triangles.len(),
            master_vertices: c.master.vertices.len(),
            candidate_lists: lists,
            mean_candidates: entries as f64 / lists.max(1) as f64,
            nodes_in_contact_final: self.last.corrected,
            nodes_in_contact_max: self.max_corrected,
            nodes_in_contact_max_step: self.max_corrected_step,
            nodes_touching_final: touching,
            max_penetration: self.max_penetration,
            max_penetration_step: self.max_penetration_step,
            final_residual_penetration: residual,
            tolerance: c.tolerance,
            seconds: self.seconds,
            share_of_step_time: if loop_seconds > 0.0 { self.seconds / loop_seconds } else { 0.0 },
            steps: self.steps,
            max_residual_penetration_verified: c.verify.then_some(self.max_residual),
            flags: self.flags.clone(),
        }
    }
}
