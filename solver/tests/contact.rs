//! Contact with a rigid master surface (docs/algorithms.md §5): the closest-node search, the
//! projection onto faces, edges and vertices, the pre-analysed extras in a concave region, a
//! block pressed onto a rigid plane against the closed-form answer, the skull case, and the
//! validation of `[contact]`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tled::case::{load, load_str};
use tled::contact::geometry::Feature;
use tled::contact::surface::{ellipsoid_triangulation, mesh_boundary};
use tled::contact::{Contact, MasterSource, MasterSurface, Side};
use tled::integrator::dr;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tled_contact_{name}_{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Deterministic numbers in [0, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn contact_for(vertices: Vec<[f64; 3]>, triangles: Vec<[usize; 3]>, open: bool, side: Side) -> Contact {
    let m = MasterSurface::new(vertices, triangles, open).unwrap();
    Contact::new(m, MasterSource::Given, side, 1e-9, "s", &[], &[])
}

fn d(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn closest_node_by_the_grid_equals_brute_force_near_vertices_and_edges() {
    let (v, t) = ellipsoid_triangulation([0.01, -0.02, 0.0], [0.08, 0.065, 0.05], 16);
    let c = contact_for(v.clone(), t.clone(), false, Side::Inside);
    let mut rng = Rng(7);
    let mut n = 0;
    let mut queries = Vec::new();
    for tri in &t {
        let [a, b, cc] = tri.map(|i| v[i]);
        // Near a vertex, near an edge midpoint, near the centroid, with offsets up to ±2 mm.
        for base in [a, [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]), 0.5 * (a[2] + b[2])], {
            std::array::from_fn(|k| (a[k] + b[k] + cc[k]) / 3.0)
        }] {
            queries.push(std::array::from_fn(|k| base[k] + 0.004 * (rng.next() - 0.5)));
        }
    }
    // Random points inside and outside the bounding box.
    for _ in 0..3000 {
        queries.push([0.3 * (rng.next() - 0.5), 0.3 * (rng.next() - 0.5), 0.3 * (rng.next() - 0.5)]);
    }
    for p in queries {
        let (gi, gd) = c.nearest_vertex(p);
        let (bi, bd) = v.iter().enumerate().map(|(i, q)| (i, d(p, *q))).fold((usize::MAX, f64::INFINITY), |a, b| {
            if b.1 < a.1 {
                b
            } else {
                a
            }
        });
        assert_eq!(gi, bi, "p = {p:?}: grid {gd}, brute force {bd}");
        n += 1;
    }
    assert!(n > 9000);
}

#[test]
fn projection_onto_face_edge_and_vertex_regions_of_a_cube() {
    // The boundary of the unit cube (one hex8): 12 triangles; the body inside.
    let m = tled::mesh::generate::box_hex8([0.0; 3], [1.0; 3], [1, 1, 1]);
    let (v, t) = mesh_boundary(&m);
    let c = contact_for(v, t, false, Side::Inside);
    // Beyond a face: the foot of the normal.
    let p = c.project([0.3, 0.6, 1.2]);
    // (The face's point may lie on the diagonal between its two triangles: an edge region.)
    assert!(p.penetrating && matches!(p.feature, Feature::Face | Feature::Edge(_)), "{p:?}");
    assert!(d(p.point, [0.3, 0.6, 1.0]) < 1e-14 && (p.distance - 0.2).abs() < 1e-14);
    // Beyond an edge (x = 1, z = 1): the point on the edge.
    let p = c.project([1.3, 0.25, 1.4]);
    assert!(p.penetrating && d(p.point, [1.0, 0.25, 1.0]) < 1e-14, "{p:?}");
    assert!((p.distance - 0.5).abs() < 1e-14);
    assert!(matches!(p.feature, Feature::Edge(_)), "{p:?}");
    // Beyond a corner: the corner.
    let p = c.project([-0.1, -0.2, 1.2]);
    assert!(p.penetrating && d(p.point, [0.0, 0.0, 1.0]) < 1e-14, "{p:?}");
    // Inside: not penetrating, and enforce leaves it alone; outside ones are moved exactly.
    let x0 = vec![[0.5, 0.5, 0.5], [0.9, 0.1, 0.95], [0.5, 0.5, 0.5], [0.5, 0.5, 0.5]];
    let u = vec![[0.0; 3], [0.0; 3], [0.8, 0.1, 0.0], [0.8, -0.75, 0.9]];
    let m2 = MasterSurface::new(
        c.master.vertices.clone(),
        c.master.triangles.iter().map(|t| t.map(|x| x as usize)).collect(),
        false,
    )
    .unwrap();
    let c = Contact::new(m2, MasterSource::Given, Side::Inside, 1e-9, "s", &[0, 1, 2, 3], &[[false; 3]; 4]);
    let mut st = c.state(4);
    let mut uu = u.clone();
    let step = c.enforce(&mut st, &x0, &mut uu);
    assert_eq!(step.corrected, 2);
    assert_eq!(uu[0], u[0]);
    assert_eq!(uu[1], u[1]);
    let pos = |k: usize| std::array::from_fn::<f64, 3, _>(|i| x0[k][i] + uu[k][i]);
    assert!(d(pos(2), [1.0, 0.6, 0.5]) < 1e-14, "{:?}", pos(2));
    assert!(d(pos(3), [1.0, 0.0, 1.0]) < 1e-14, "{:?}", pos(3));
    assert!((step.max_penetration - d([1.3, -0.25, 1.4], [1.0, 0.0, 1.0])).abs() < 1e-14);
    assert_eq!(st.flags, vec![0, 0, 1, 1]);
    // The side: for a body outside the cube (an indenter), the inside points penetrate.
    let m3 = MasterSurface::new(
        c.master.vertices.clone(),
        c.master.triangles.iter().map(|t| t.map(|x| x as usize)).collect(),
        false,
    )
    .unwrap();
    let c3 = Contact::new(m3, MasterSource::Given, Side::Outside, 1e-9, "s", &[], &[]);
    let p = c3.project([0.5, 0.5, 0.9]);
    assert!(p.penetrating && d(p.point, [0.5, 0.5, 1.0]) < 1e-14);
    assert!(!c3.project([0.5, 0.5, 1.1]).penetrating);
}

#[test]
fn search_equals_brute_force_near_a_curved_master() {
    let (v, t) = ellipsoid_triangulation([0.0; 3], [0.08, 0.065, 0.065], 24);
    let c = contact_for(v, t, false, Side::Inside);
    let mut rng = Rng(11);
    let mut penetrating = 0;
    for _ in 0..6000 {
        // Directions over the sphere, radii from 0.9 to 1.05 of the ellipsoid's.
        let z = 2.0 * rng.next() - 1.0;
        let phi = 2.0 * std::f64::consts::PI * rng.next();
        let r = (1.0 - z * z).sqrt();
        let s = 0.9 + 0.15 * rng.next();
        let p = [0.08 * s * r * phi.cos(), 0.065 * s * r * phi.sin(), 0.065 * s * z];
        let a = c.project(p);
        let b = c.project_brute_force(p);
        if b.distance <= c.exact_depth {
            assert!((a.distance - b.distance).abs() <= 1e-14, "p = {p:?}: {a:?} vs {b:?}");
            assert!(d(a.point, b.point) <= 1e-12, "p = {p:?}: {a:?} vs {b:?}");
        }
        assert_eq!(a.penetrating, b.penetrating, "p = {p:?}");
        assert_eq!(
            b.penetrating,
            (0..3).map(|k| (p[k] / [0.08, 0.065, 0.065][k]).powi(2)).sum::<f64>() > 1.0 + 1e-3
                || b.penetrating && b.distance < 1e-3
        );
        penetrating += usize::from(a.penetrating);
    }
    assert!(penetrating > 600 && penetrating < 5400, "{penetrating}");
}

/// A bowl: a large flat bottom triangle (circumradius 1, z = 0) with a wall above each of its
/// edges; the wall vertices are closer to the bottom's centre than the bottom's own vertices.
fn bowl() -> (Vec<[f64; 3]>, Vec<[usize; 3]>) {
    let corner = |k: usize| {
        let a = 2.0 * std::f64::consts::PI * k as f64 / 3.0;
        [a.cos(), a.sin(), 0.0]
    };
    let (a, b, c) = (corner(0), corner(1), corner(2));
    let wall = |p: [f64; 3], q: [f64; 3]| {
        let m = [0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1])];
        let l = (m[0] * m[0] + m[1] * m[1]).sqrt();
        [m[0] * (l + 0.05) / l, m[1] * (l + 0.05) / l, 0.3]
    };
    let v = vec![a, b, c, wall(a, b), wall(b, c), wall(c, a)];
    // 0 A, 1 B, 2 C, 3 W_AB, 4 W_BC, 5 W_CA; normals towards the bowl's inside (up / inwards).
    let t = vec![[0, 1, 2], [1, 0, 3], [2, 1, 4], [0, 2, 5], [1, 3, 4], [2, 4, 5], [0, 5, 3]];
    (v, t)
}

#[test]
fn concave_bowl_catches_what_the_closest_nodes_own_faces_miss() {
    let (v, t) = bowl();
    let c = contact_for(v.clone(), t.clone(), true, Side::Outside);
    // The inside of the bowl is the normals' side everywhere.
    assert!(c.master.face_normals[0][2] > 0.99);
    let p = [0.0, 0.0, -0.01];
    let (cv, _) = c.nearest_vertex(p);
    assert!(cv >= 3, "the closest master node is a wall node, not a bottom one ({cv})");
    // The closest node's own faces only: the walls, on whose inner side p lies.
    let own = c.own_face_count(cv);
    assert!(own < c.candidates_of(cv).count(), "the bowl's bottom is a pre-analysed extra");
    let mut best = (f64::INFINITY, [0.0; 3], 0usize);
    for (f, _) in c.candidates_of(cv).take(own) {
        assert!(!t[f].contains(&0) || t[f].contains(&cv), "own faces touch the node");
        let tri = c.master.triangles[f].map(|i| v[i as usize]);
        let (q, _) = tled::contact::geometry::closest_point_triangle(p, tri[0], tri[1], tri[2]);
        if d(p, q) < best.0 {
            best = (d(p, q), q, f);
        }
    }
    let n = c.master.face_normals[best.2];
    let side = (0..3).map(|k| (p[k] - best.1[k]) * n[k]).sum::<f64>();
    assert!(side > 0.0 && best.0 > 0.2, "own faces alone see no penetration (side {side}, distance {})", best.0);
    // With the extras: caught, projected onto the bottom.
    let pr = c.project(p);
    assert!(pr.penetrating && pr.face == 0 && d(pr.point, [0.0, 0.0, 0.0]) < 1e-14, "{pr:?}");
    assert!((pr.distance - 0.01).abs() < 1e-14);
    // Above the bottom, inside the bowl: free.
    assert!(!c.project([0.0, 0.0, 0.01]).penetrating);
}

const BLOCK: &str = r#"
name = "block_on_plane"
[mesh]
type = "box"
size = [1.0, 1.0, 1.0]
cells = [3, 3, 3]
[materials.m]
model = "neo_hookean"
youngs_modulus = 3000.0
poisson_ratio = 0.4
density = 1000.0
[[element_sets]]
name = "body"
material = "m"
formulation = "hex8_ui"
[node_sets.bottom]
plane = { axis = "z", value = 0.0 }
[node_sets.top]
plane = { axis = "z", value = 1.0 }
[node_sets.x0]
plane = { axis = "x", value = 0.0 }
[node_sets.y0]
plane = { axis = "y", value = 0.0 }
[boundary.press]
type = "displacement"
set = "top"
value = [0.0, 0.0, -0.2]
dofs = ["z"]
duration = 1.0
[boundary.sym_x]
type = "fixed"
set = "x0"
dofs = ["x"]
[boundary.sym_y]
type = "fixed"
set = "y0"
dofs = ["y"]
[solver]
type = "dr"
tolerance = 1e-9
load_iterations = 300
"#;

/// A triangulated square [−1, 2]² at z = z0, normals up, as ASCII STL (2 × n² triangles).
fn plane_stl(path: &Path, z0: f64, n: usize) {
    let mut s = String::from("solid plane\n");
    let x = |i: usize| -1.0 + 3.0 * i as f64 / n as f64;
    for j in 0..n {
        for i in 0..n {
            let q = [[x(i), x(j)], [x(i + 1), x(j)], [x(i + 1), x(j + 1)], [x(i), x(j + 1)]];
            for t in [[0, 1, 2], [0, 2, 3]] {
                s.push_str("facet normal 0 0 1\nouter loop\n");
                for k in t {
                    s.push_str(&format!("vertex {} {} {z0}\n", q[k][0], q[k][1]));
                }
                s.push_str("endloop\nendfacet\n");
            }
        }
    }
    s.push_str("endsolid plane\n");
    std::fs::write(path, s).unwrap();
}

/// Lateral stretch of homogeneous uniaxial compression to axial stretch λ of the decoupled
/// neo-Hookean material (lateral Cauchy stress μ J^(−5/3) (λl² − λ²)/3 + κ (J − 1) = 0).
fn lateral_stretch(lambda: f64, e: f64, nu: f64) -> f64 {
    let mu = e / (2.0 * (1.0 + nu));
    let kappa = e / (3.0 * (1.0 - 2.0 * nu));
    let g = |l: f64| {
        let j = l * l * lambda;
        mu * j.powf(-5.0 / 3.0) * (l * l - lambda * lambda) / 3.0 + kappa * (j - 1.0)
    };
    let (mut lo, mut hi) = (1.0, 2.0);
    for _ in 0..200 {
        let m = 0.5 * (lo + hi);
        if g(m) > 0.0 {
            hi = m
        } else {
            lo = m
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn block_pressed_onto_a_rigid_plane_slides_freely() {
    let dir = scratch("plane");
    plane_stl(&dir.join("plane.stl"), 0.0, 2);
    let text = format!(
        "{BLOCK}\n[contact]\nslave = \"bottom\"\nside = \"outside\"\nopen = true\nmaster = {{ type = \"stl\", file = \"plane.stl\" }}\n"
    );
    let mut case = load_str(&text, &dir.join("case.toml"), None).unwrap();
    Arc::get_mut(case.model.contact.as_mut().unwrap()).unwrap().verify = true;
    let r = dr::run(&case.model, &case.dr, None).unwrap();
    assert!(r.converged());
    let rep = r.contact.as_ref().unwrap();
    // All 16 bottom nodes are held by the plane; nothing is left below it, at any step.
    assert_eq!((rep.slave_nodes, rep.excluded_prescribed), (16, 0));
    assert_eq!(rep.nodes_in_contact_final, 16);
    assert!(rep.max_penetration > 0.0);
    assert!(rep.max_residual_penetration_verified.unwrap() <= 1e-12, "{rep:?}");
    let x = &case.model.nodes;
    let lo = x.iter().zip(&r.u).map(|(x, u)| x[2] + u[2]).fold(f64::INFINITY, f64::min);
    assert!(lo >= -1e-12, "a node is {lo} below the plane");
    // The closed-form homogeneous answer: u_z = −0.2 z, u_x = (λl − 1) x, u_y = (λl − 1) y.
    let ll = lateral_stretch(0.8, 3000.0, 0.4);
    let mut worst = 0.0f64;
    for (x, u) in x.iter().zip(&r.u) {
        let exact = [(ll - 1.0) * x[0], (ll - 1.0) * x[1], -0.2 * x[2]];
        worst = worst.max(d(*u, exact));
    }
    assert!(worst < 1e-6, "largest difference from the homogeneous answer {worst:e} m (λl = {ll})");
    // The same with a closed master from a volume mesh file (a rigid slab below the block, the
    // body outside it): the boundary faces of the slab's hex mesh.
    let slab = tled::mesh::generate::box_hex8([-1.0, -1.0, -0.5], [3.0, 3.0, 0.5], [3, 3, 1]);
    tled::mesh::vtu::write_vtu(&dir.join("slab.vtu"), &slab, &[], &[]).unwrap();
    let text = format!(
        "{BLOCK}\n[contact]\nslave = \"bottom\"\nside = \"outside\"\nmaster = {{ type = \"mesh\", file = \"slab.vtu\" }}\n"
    );
    let sc = load_str(&text, &dir.join("case.toml"), None).unwrap();
    let sm = &sc.model.contact.as_ref().unwrap().master;
    assert!(sm.closed && sm.triangles.len() == 2 * (2 * 9 + 2 * 3 + 2 * 3));
    let rs = dr::run(&sc.model, &sc.dr, None).unwrap();
    let diff = r.u.iter().zip(&rs.u).map(|(a, b)| d(*a, *b)).fold(0.0, f64::max);
    assert!(diff < 1e-9, "plane vs slab: {diff:e} m");
    // The same block on rollers (u_z = 0 at the bottom) gives the same state.
    let rollers = format!("{BLOCK}\n[boundary.roll]\ntype = \"fixed\"\nset = \"bottom\"\ndofs = [\"z\"]\n");
    let rc = load_str(&rollers, &dir.join("case.toml"), None).unwrap();
    let rr = dr::run(&rc.model, &rc.dr, None).unwrap();
    let diff = r.u.iter().zip(&rr.u).map(|(a, b)| d(*a, *b)).fold(0.0, f64::max);
    assert!(diff < 1e-6, "contact vs rollers: {diff:e} m");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn block_dropped_onto_a_plane_by_tled_stays_above_it() {
    // TLED: the top face driven down 0.2 m with the bottom starting 0.05 m above the plane;
    // every step is verified (no slave node below the plane after the correction).
    let dir = scratch("plane_tled");
    plane_stl(&dir.join("plane.stl"), -0.05, 1);
    let text = BLOCK.replace(
        "type = \"dr\"\ntolerance = 1e-9\nload_iterations = 300",
        "type = \"tled\"\nend_time = 2.0\ndamping = 20.0",
    );
    let text = format!(
        "{text}\n[contact]\nslave = \"bottom\"\nside = \"outside\"\nopen = true\nmaster = {{ type = \"stl\", file = \"plane.stl\" }}\n"
    );
    let mut case = load_str(&text, &dir.join("case.toml"), None).unwrap();
    Arc::get_mut(case.model.contact.as_mut().unwrap()).unwrap().verify = true;
    let r = tled::integrator::tled::run(&case.model, &case.tled, None).unwrap();
    let rep = r.contact.as_ref().unwrap();
    assert!(rep.nodes_in_contact_max == 16 && rep.max_residual_penetration_verified.unwrap() <= 1e-12, "{rep:?}");
    let lo = case.model.nodes.iter().zip(&r.u).map(|(x, u)| x[2] + u[2]).fold(f64::INFINITY, f64::min);
    assert!(lo >= -0.05 - 1e-12, "{lo}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn skull_case_coarse_converges_in_contact_without_penetration() {
    let mut case = load(&repo().join("cases/skull_contact/case.toml"), Some("coarse")).unwrap();
    Arc::get_mut(case.model.contact.as_mut().unwrap()).unwrap().verify = true;
    let r = dr::run(&case.model, &case.dr, None).unwrap();
    assert!(r.converged(), "{:?}", r.status);
    let rep = r.contact.as_ref().unwrap();
    assert!(rep.nodes_in_contact_final > 20, "{rep:?}");
    assert!(rep.max_residual_penetration_verified.unwrap() <= rep.tolerance, "{rep:?}");
    // The final state, by testing every face: no slave node beyond the tolerance outside the
    // skull, and the contact nodes lie on it.
    let c = case.model.contact.as_ref().unwrap();
    let mut on = 0;
    for &n in &c.slaves {
        let n = n as usize;
        let p: [f64; 3] = std::array::from_fn(|k| case.model.nodes[n][k] + r.u[n][k]);
        let pr = c.project_brute_force(p);
        assert!(!pr.penetrating || pr.distance <= c.tolerance, "node {n}: {pr:?}");
        on += usize::from(pr.distance <= c.tolerance);
    }
    assert!(on >= rep.nodes_in_contact_final, "{on}");
    // The brain went down: the patch by 40 mm, the bottom by the 15 mm gap at most.
    let min_uz = r.u.iter().map(|u| u[2]).fold(f64::INFINITY, f64::min);
    assert!((min_uz + 0.04).abs() < 1e-9, "{min_uz}");
}

// ---------------------------------------------------------------- validation

fn skull_text() -> String {
    std::fs::read_to_string(repo().join("cases/skull_contact/case.toml")).unwrap()
}

fn err_of(text: &str, dir: &Path) -> String {
    match load_str(text, &dir.join("case.toml"), Some("coarse")) {
        Ok(_) => panic!("expected an error"),
        Err(e) => {
            let s = e.to_string();
            assert!(s.contains("case.toml"), "message does not name the file: {s}");
            s
        }
    }
}

#[test]
fn bad_contact_input_is_named() {
    let dir = scratch("bad");
    // A coarse skull (divisions 8) keeps the loads quick; the field text is otherwise the case's.
    let base = skull_text().replace("divisions = 64 }", "divisions = 8 }");
    let master =
        "master = { type = \"ellipsoid\", center = [0.0, 0.0, 0.0], semi_axes = [0.080, 0.065, 0.065], divisions = 8 }";
    assert!(base.contains(master));
    let with = |m: &str| base.replace(master, m);
    // Unknown master type.
    let e = err_of(&with("master = { type = \"sphere\", radius = 1.0 }"), &dir);
    assert!(e.contains("contact.master") && e.contains("sphere"), "{e}");
    // Semi-axes ≤ 0.
    let e = err_of(&with("master = { type = \"ellipsoid\", center = [0.0, 0.0, 0.0], semi_axes = [0.08, -0.065, 0.0], divisions = 8 }"), &dir);
    assert!(e.contains("contact.master.semi_axes[1] = -0.065") && e.contains("semi_axes[2] = 0"), "{e}");
    // Divisions too small.
    let e = err_of(&with("master = { type = \"ellipsoid\", center = [0.0, 0.0, 0.0], semi_axes = [0.08, 0.065, 0.065], divisions = 2 }"), &dir);
    assert!(e.contains("contact.master.divisions = 2"), "{e}");
    // Missing file.
    let e = err_of(&with("master = { type = \"stl\", file = \"skull.stl\" }"), &dir);
    assert!(e.contains("contact.master.file") && e.contains("skull.stl") && e.contains("no such file"), "{e}");
    let e = err_of(&with("master = { type = \"mesh\", file = \"skull.obj\" }"), &dir);
    assert!(e.contains("contact.master.file") && e.contains("skull.obj"), "{e}");
    // Open surface without open = true; then accepted with it.
    plane_stl(&dir.join("plane.stl"), -0.06, 2);
    let e = err_of(&with("master = { type = \"stl\", file = \"plane.stl\" }"), &dir);
    assert!(e.contains("contact.master") && e.contains("plane.stl") && e.contains("open"), "{e}");
    assert!(e.contains("contact.open = true"), "{e}");
    // Inconsistent orientation: a closed ellipsoid STL with one triangle reversed.
    let (v, mut t) = ellipsoid_triangulation([0.0; 3], [0.08, 0.065, 0.065], 6);
    t[5].swap(1, 2);
    let mut s = String::from("solid skull\n");
    for tri in &t {
        s.push_str("facet normal 0 0 0\nouter loop\n");
        for &k in tri {
            s.push_str(&format!("vertex {:?} {:?} {:?}\n", v[k][0], v[k][1], v[k][2]));
        }
        s.push_str("endloop\nendfacet\n");
    }
    s.push_str("endsolid skull\n");
    std::fs::write(dir.join("bad.stl"), s).unwrap();
    let e = err_of(&with("master = { type = \"stl\", file = \"bad.stl\" }"), &dir);
    assert!(e.contains("contact.master") && e.contains("bad.stl") && e.contains("inconsistently oriented"), "{e}");
    // Slave set missing.
    let e = err_of(&base.replace("slave = \"surface\"", "slave = \"surfce\""), &dir);
    assert!(e.contains("contact.slave") && e.contains("surfce") && e.contains("did you mean `surface`"), "{e}");
    // Slave set empty: every node prescribed (the patch only).
    let e = err_of(&base.replace("slave = \"surface\"", "slave = \"patch\""), &dir);
    assert!(e.contains("contact.slave") && e.contains("'patch'") && e.contains("prescribed"), "{e}");
    // Tolerance and side.
    let e = err_of(&base.replace("tolerance = 1e-6            #", "tolerance = -1.0            #"), &dir);
    assert!(e.contains("contact.tolerance = -1"), "{e}");
    let e = err_of(&base.replace("side = \"inside\"", "side = \"inner\""), &dir);
    assert!(e.contains("contact") && e.contains("inner"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn mesh_json_carries_the_contact_block() {
    let case = load(&repo().join("cases/skull_contact/case.toml"), Some("coarse")).unwrap();
    let j = case.problem_json("mesh.vtu");
    let c = &j["contact"];
    assert_eq!(c["slave_set"], "surface");
    assert_eq!(c["side"], "inside");
    assert_eq!(c["open"], false);
    assert_eq!(c["tolerance"], 1e-6);
    let m = &c["master"];
    assert_eq!(m["type"], "ellipsoid");
    assert_eq!(m["semi_axes"], serde_json::json!([0.080, 0.065, 0.065]));
    assert_eq!(m["num_triangles"], 12 * 64 * 64);
    let chord = m["max_chord_error"].as_f64().unwrap();
    assert!(chord > 1e-6 && chord < 2e-5, "{chord}");
    assert!(j["node_sets"]["surface"].as_array().unwrap().len() > 100);
    // No contact: no block.
    let plain = load(&repo().join("cases/ellipsoid/case.toml"), Some("coarse")).unwrap();
    assert!(plain.problem_json("mesh.vtu").get("contact").is_none());
}

#[test]
fn enforcement_is_the_same_on_1_and_2_threads() {
    // 3000 slave nodes (more than one parallel chunk) around a skull, some penetrating.
    let (v, t) = ellipsoid_triangulation([0.0; 3], [0.08, 0.065, 0.065], 16);
    let m = MasterSurface::new(v, t, false).unwrap();
    let mut rng = Rng(5);
    let x0: Vec<[f64; 3]> = (0..3000)
        .map(|_| {
            let s = 0.95 + 0.1 * rng.next();
            let z = 2.0 * rng.next() - 1.0;
            let phi = 2.0 * std::f64::consts::PI * rng.next();
            let r = (1.0 - z * z).sqrt();
            [0.08 * s * r * phi.cos(), 0.065 * s * r * phi.sin(), 0.065 * s * z]
        })
        .collect();
    let nodes: Vec<usize> = (0..x0.len()).collect();
    let c = Contact::new(m, MasterSource::Given, Side::Inside, 1e-9, "s", &nodes, &[]);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut st = c.state(x0.len());
            let mut u = vec![[0.0; 3]; x0.len()];
            let a = c.enforce(&mut st, &x0, &mut u);
            // A second step after a small uniform outward motion.
            for (ui, x) in u.iter_mut().zip(&x0) {
                for k in 0..3 {
                    ui[k] += 0.002 * x[k];
                }
            }
            let b = c.enforce(&mut st, &x0, &mut u);
            (a, b, u, st.flags.clone())
        })
    };
    let (a1, b1, u1, f1) = run(1);
    let (a2, b2, u2, f2) = run(2);
    assert!(a1.corrected > 100 && b1.corrected > a1.corrected, "{a1:?} {b1:?}");
    assert_eq!((a1, b1, &f1), (a2, b2, &f2));
    assert!(u1.iter().zip(&u2).all(|(p, q)| p.iter().zip(q).all(|(x, y)| x.to_bits() == y.to_bits())));
}
