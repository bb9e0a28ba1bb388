//! GPU backend (wgpu compute shaders, WGSL): the whole TLED step or DR iteration on the device
//! (docs/algorithms.md §6), for models of hex8_ui (with or without hourglass control), hex8_ps,
//! tet4, tet4_anp and tet4_ianp blocks (mixed) with neo-Hookean materials.
//!
//! Per iteration, all on the device and recorded into one command buffer per batch:
//! 0. `average.wgsl` (only with ANP/IANP blocks): each averaged tet's V0 J or V0 p, then per node
//!    their sum through the average's node → value incidence, times 1/ΣV0;
//! 1. `hex8.wgsl`, `hex8_ps.wgsl` (both after `hex8_common.wgsl`), `tet4.wgsl`: per-element nodal
//!    forces into the element's own slots (one dispatch per block, one thread per element);
//! 2. `update.wgsl`: per node, the gather of its slots through the model's node → slot
//!    incidence (CSR, fixed order: no atomics, deterministic), the displacement update (TLED
//!    central difference with mass-proportional damping, or the DR update), the prescribed DOFs
//!    (curve values computed on the device from the iteration count) and workgroup partial
//!    reductions (TLED: kinetic energy, largest velocity, support work; DR: ‖Δu‖∞, Δu^{n+1}·Δu^n);
//! 3. `reduce.wgsl`: a tree of 256-wide levels down to one value (fixed-size loops only: lavapipe
//!    stops a shader loop after 65535 iterations, so no loop depends on the problem size);
//! 4. `control.wgsl`: one thread with the scalar loop logic (TLED energy sums; DR termination
//!    estimate, hold count and growth watchdog), which stops the rest of the batch when needed.
//!
//! State: u as a compensated f32 pair (hi + lo, updated by Fast2Sum) and the increment
//! Δu = u^n − u^{n−1}, updated in place per node; the central difference is written in
//! increments, u^{n+1} = u^n + β Δu − A F. Both matter in f32: with u^{n+1} = A(R − F) + B u^n +
//! C u^{n−1} and B, C rounded separately, B + C ≠ 1 acts as a spurious spring to the origin, and
//! a plain f32 u cannot take steps below its rounding unit (0.5 m × 6e-8), so the damped column
//! stopped short of equilibrium by 0.37 mm (measured, 6.4e-4 of the imposed displacement).
//! The force kernel forms each element's displacements relative to its first node from the pairs.
//! Host read-backs: a 96-byte control block after every batch (progress, stop reason), and the
//! displacement at TLED energy checks (every `check_every` steps; strain energy evaluated on the
//! host in f64), at DR refreshes (every `refresh_every` iterations: the Rayleigh quotient, the
//! fixed point and the eigenvalue-bound re-check run on the host in f64, exactly as in
//! integrator::dr, from the device's displacement) and at the end (reactions and outputs from
//! f64 forces of the device's final displacement).
//!
//! Precision: f32 on the device (as the reference's CUDA code). SHADER_F64 is not used yet.
//! Unsupported (refused, naming the feature): hex8_full, tet4_vanp, St Venant–Kirchhoff,
//! more than 16 distinct load curves, meshes whose buffers exceed the adapter's binding limit.

use std::borrow::Cow;
use std::time::Instant;

use bytemuck::{Pod, Zeroable};

use crate::element::{hex8::Hex8Ui, hex8_ps::Hex8Ps, tet4::Tet4, ElementCheck, Formulation, MaterialLaw};
use crate::error::{Diagnostic, Error, Result};
use crate::integrator::dr::{self, DrParams, DrResult, FictitiousMass, MassReport};
use crate::integrator::tled::{choose_dt, EnergySample, TledParams, TledResult};
use crate::integrator::{Progress, Status};
use crate::material::NeoHookean;
use crate::model::{Curve, Model};

const COMMON: &str = include_str!("common.wgsl");
const HEX8_COMMON: &str = include_str!("hex8_common.wgsl");
const HEX8: &str = include_str!("hex8.wgsl");
const HEX8_PS: &str = include_str!("hex8_ps.wgsl");
const UPDATE: &str = include_str!("update.wgsl");
const REDUCE: &str = include_str!("reduce.wgsl");
const CONTROL: &str = include_str!("control.wgsl");
const TET4: &str = include_str!("tet4.wgsl");
const AVERAGE: &str = include_str!("average.wgsl");

/// A quotient after loading above this many times the smallest accepted one is f32 round-off
/// ([`crate::integrator::control::Quotient::PrecisionFloor`]).
pub const PRECISION_FLOOR_JUMP: f64 = 4.0;

/// Most distinct load curves a model may use on the device (the uniform table's size).
pub const MAX_CURVES: usize = 16;
const FORCE_WG: u32 = 64;
const NODE_WG: u32 = 256;
const NO_ELEMENT: u32 = u32::MAX;

/// An adapter and its device, requested with the adapter's own limits.
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
}

impl Gpu {
    /// The first adapter wgpu finds (high-performance preference; `WGPU_BACKEND` etc. respected).
    /// Err with a message when there is none (no driver: install e.g. mesa-vulkan-drivers).
    pub fn new() -> std::result::Result<Gpu, String> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            ..Default::default()
        }))
        .map_err(|e| {
            format!(
                "no GPU adapter found ({e}); the GPU backend needs a Vulkan, Metal or DX12 driver (on Debian: apt-get install mesa-vulkan-drivers libvulkan1 for the CPU adapter lavapipe)"
            )
        })?;
        let info = adapter.get_info();
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("tled"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| format!("GPU adapter '{}' refused a device: {e}", info.name))?;
        Ok(Gpu { device, queue, info, limits })
    }

    /// "name (backend, device type)".
    pub fn describe(&self) -> String {
        format!(
            "{} ({:?}, {:?}, driver {} {})",
            self.info.name, self.info.backend, self.info.device_type, self.info.driver, self.info.driver_info
        )
    }

    /// True for a CPU (software) adapter such as lavapipe.
    pub fn is_cpu(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }
}

/// Why the GPU backend cannot run this model (the missing feature), or None.
pub fn unsupported(model: &Model) -> Option<String> {
    if model.contact.is_some() {
        return Some("contact ([contact]) is not implemented on the GPU backend".to_string());
    }
    if model.mirror.is_some() {
        return Some("solver.mirror_symmetry is not implemented on the GPU backend".to_string());
    }
    for b in &model.blocks {
        let f = b.formulation();
        if !matches!(
            f,
            Formulation::Hex8Ui
                | Formulation::Hex8Ps
                | Formulation::Tet4
                | Formulation::Tet4Anp
                | Formulation::Tet4Ianp
        ) {
            return Some(format!(
                "element set '{}': formulation {} is not implemented on the GPU backend (only hex8_ui, hex8_ps, tet4, tet4_anp, tet4_ianp)",
                b.name(),
                f.name()
            ));
        }
        if !matches!(b.material().law, MaterialLaw::NeoHookean(_)) {
            return Some(format!(
                "element set '{}': material law St Venant–Kirchhoff is not implemented on the GPU backend (only neo-Hookean)",
                b.name()
            ));
        }
    }
    if distinct_curves(model).len() > MAX_CURVES {
        return Some(format!("more than {MAX_CURVES} distinct load curves are not supported on the GPU backend"));
    }
    None
}

fn distinct_curves(model: &Model) -> Vec<Curve> {
    let mut v: Vec<Curve> = Vec::new();
    for c in &model.constraints.curve {
        if !v.contains(c) {
            v.push(*c);
        }
    }
    v
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct Params {
    n_nodes: u32,
    n_elems: u32,
    mode: u32,
    final_index: u32,
    t_scale: f32,
    damping: f32,
    load_now: u32,
    load_iters: u32,
    alpha: f32,
    beta: f32,
    est_factor: f32,
    tolerance: f32,
    settled: u32,
    hold_needed: u32,
    pad: [u32; 2],
    curves: [[f32; 4]; MAX_CURVES],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Debug, Default)]
struct BlockU {
    elem_offset: u32,
    count: u32,
    slot_offset: u32,
    first_global: u32,
    n_nodes: u32,
    value_offset: u32,
    nodal_base: u32,
    inc_base: u32,
    mode: u32,
    pad: [u32; 3],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Debug, Default)]
struct Ctrl {
    iter: u32,
    stop: u32,
    hold: u32,
    growth_run: u32,
    bad: u32,
    pad0: [u32; 3],
    max_du: f32,
    prev_max_du: f32,
    dot: f32,
    ratio: f32,
    estimate: f32,
    growth_total: f32,
    kinetic: f32,
    vmax: f32,
    w_ext: f32,
    d_damp: f32,
    pad1: [f32; 2],
}

const STOP_CONVERGED: u32 = 2;
const STOP_WATCHDOG: u32 = 3;
const STOP_BAD_ELEMENT: u32 = 4;
const STOP_ESTIMATE: u32 = 5;

/// Workgroup grid for `count` items of `wg` threads: (x, y) with x ≤ the per-dimension limit.
fn grid(count: usize, wg: u32, max_dim: u32) -> (u32, u32) {
    let groups = count.div_ceil(wg as usize).max(1) as u64;
    let x = groups.min(max_dim as u64);
    (x as u32, groups.div_ceil(x) as u32)
}

/// Which force shader runs a block.
#[derive(Clone, Copy, Debug)]
enum ForceKernel {
    Hex8,
    Hex8Ps,
    Tet4,
}

/// Device buffers, pipelines and bind groups of one run (created once; nothing in the loop).
struct DeviceRun<'g> {
    gpu: &'g Gpu,
    n: usize,
    params_buf: wgpu::Buffer,
    u_buf: wgpu::Buffer,
    nodes_buf: wgpu::Buffer,
    ctrl_buf: wgpu::Buffer,
    staging: wgpu::Buffer,
    pipelines: [wgpu::ComputePipeline; 8],
    /// Per iteration, in order: (pipeline index, bind group, workgroup grid).
    passes: Vec<(usize, wgpu::BindGroup, (u32, u32))>,
    params: Params,
    /// Host scratch for read-backs (allocated once).
    host_f32: Vec<f32>,
}

fn f32x4(v: [f64; 4]) -> [u32; 4] {
    v.map(|x| (x as f32).to_bits())
}

impl<'g> DeviceRun<'g> {
    /// Upload the model. `node_coef[i]` is the (A, B, C, m) or (1/m, 0, 0, m) of node i.
    fn new(gpu: &'g Gpu, model: &Model, mode: u32, node_coef: &[[f64; 4]]) -> Result<Self> {
        if let Some(why) = unsupported(model) {
            return Err(Error::msg(format!("the GPU backend cannot run this case: {why}")));
        }
        let n = model.num_nodes();
        let ne = model.num_elements();
        let dev = &gpu.device;
        // Element data per kernel: hex8_ui (10 vec4 per element, element::hex8::Hex8Pre in f32),
        // hex8_ps (23 vec4, element::hex8_ps::Hex8PsPre) and tet4 (4 vec4), each block one
        // dispatch with its own BlockU.
        let (mut hconn, mut hpre, mut tconn, mut tpre) = (Vec::new(), Vec::<f32>::new(), Vec::new(), Vec::<f32>::new());
        let (mut pconn, mut ppre) = (Vec::new(), Vec::<f32>::new());
        let mut blocks_u: Vec<(ForceKernel, BlockU)> = Vec::new();
        for (bi, b) in model.blocks.iter().enumerate() {
            let MaterialLaw::NeoHookean(m) = b.material().law else { unreachable!("checked by unsupported()") };
            let mut bu = BlockU {
                count: b.len() as u32,
                slot_offset: model.slot_offsets[bi] as u32,
                first_global: b.first_element() as u32,
                n_nodes: n as u32,
                ..Default::default()
            };
            if let Some(h) = b.downcast::<Hex8Ui, NeoHookean>() {
                bu.elem_offset = (hconn.len() / 8) as u32;
                for (c, p) in h.conn.iter().zip(&h.pre) {
                    hconn.extend_from_slice(c);
                    for row in &p.dh {
                        hpre.extend(row.iter().map(|&v| v as f32));
                    }
                    for row in &p.xg {
                        hpre.extend(row.iter().map(|&v| v as f32));
                    }
                    hpre.extend([p.v0 as f32, p.k_hg as f32, m.mu as f32, m.kappa as f32]);
                }
                blocks_u.push((ForceKernel::Hex8, bu));
            } else if let Some(h) = b.downcast::<Hex8Ps, NeoHookean>() {
                bu.elem_offset = (pconn.len() / 8) as u32;
                for (c, p) in h.conn.iter().zip(&h.pre) {
                    pconn.extend_from_slice(c);
                    for row in p.dh.iter().chain(&p.gamma_rows()) {
                        ppre.extend(row.iter().map(|&v| v as f32));
                    }
                    for i in 0..3 {
                        ppre.extend([p.r0[(i, 0)] as f32, p.r0[(i, 1)] as f32, p.r0[(i, 2)] as f32, 0.0]);
                    }
                    let k = h.kernel.stiffness(p);
                    for b in &k.bend {
                        ppre.extend([b[0] as f32, b[1] as f32, b[2] as f32, 0.0]);
                    }
                    ppre.extend([k.twist[0] as f32, k.twist[1] as f32, k.twist[2] as f32, p.v0 as f32]);
                    ppre.extend([k.warp[0] as f32, k.warp[1] as f32, k.warp[2] as f32, 0.0]);
                    ppre.extend([m.mu as f32, m.kappa as f32, 0.0, 0.0]);
                }
                blocks_u.push((ForceKernel::Hex8Ps, bu));
            } else if let Some(t) = b.downcast::<Tet4, NeoHookean>() {
                bu.elem_offset = (tconn.len() / 4) as u32;
                let (scale, shift, averaged) = match t.kernel.volumetric {
                    crate::element::tet4::Volumetric::Element => (0.0, 0.0, 0.0),
                    crate::element::tet4::Volumetric::NodalVolume => (1.0, 0.0, 1.0),
                    crate::element::tet4::Volumetric::NodalPressure => (1.0 / m.kappa, 1.0, 1.0),
                    crate::element::tet4::Volumetric::NodalStrain => unreachable!("checked by unsupported()"),
                };
                if let Some(g) = model.block_average[bi] {
                    bu.nodal_base = (g * n) as u32;
                }
                for (c, p) in t.conn.iter().zip(&t.pre) {
                    tconn.extend_from_slice(c);
                    for (d, w) in p.dinv.iter().zip([p.v0, m.mu, m.kappa]) {
                        tpre.extend([d[0] as f32, d[1] as f32, d[2] as f32, w as f32]);
                    }
                    tpre.extend([scale as f32, shift as f32, averaged as f32, 0.0]);
                }
                blocks_u.push((ForceKernel::Tet4, bu));
            } else {
                unreachable!("checked by unsupported()")
            }
        }
        // Averages: element values (all averages concatenated), node → value CSRs, 1/ΣV0.
        let mut avg_inc: Vec<u32> = Vec::new();
        let mut inv_volume: Vec<f32> = Vec::new();
        let mut avg_values = 0usize;
        // (value pass BlockU per member block, node pass BlockU)
        let mut avg_passes: Vec<(Vec<BlockU>, BlockU)> = Vec::new();
        for (g, avg) in model.averages.iter().enumerate() {
            let mode = u32::from(avg.kind == crate::element::tet4::Volumetric::NodalPressure);
            let inc_base = avg_inc.len() as u32;
            avg_inc.extend_from_slice(&avg.incidence.offsets);
            avg_inc.extend_from_slice(&avg.incidence.slots);
            inv_volume.extend(avg.inv_volume.iter().map(|&v| v as f32));
            let members = avg
                .blocks
                .iter()
                .zip(&avg.value_offsets)
                .map(|(&bi, &vo)| BlockU { value_offset: (avg_values + vo) as u32, mode, ..blocks_u[bi].1 })
                .collect();
            let node_pass = BlockU {
                n_nodes: n as u32,
                value_offset: avg_values as u32,
                nodal_base: (g * n) as u32,
                inc_base,
                mode,
                ..Default::default()
            };
            avg_passes.push((members, node_pass));
            avg_values += avg.num_values;
        }
        let mut inc: Vec<u32> = model.incidence.offsets.clone();
        inc.extend_from_slice(&model.incidence.slots);
        // Node data: coefficients, prescribed values and curve indices (the last constraint of a
        // DOF wins, as in Constraints::apply).
        let curves = distinct_curves(model);
        let mut nodes: Vec<[u32; 12]> = node_coef
            .iter()
            .map(|c| {
                let mut r = [0u32; 12];
                r[..4].copy_from_slice(&f32x4(*c));
                r[8..11].fill(u32::MAX);
                r
            })
            .collect();
        let cons = &model.constraints;
        for k in 0..cons.len() {
            let (i, d) = (cons.node[k] as usize, cons.dof[k] as usize);
            nodes[i][4 + d] = (cons.value[k] as f32).to_bits();
            nodes[i][8 + d] = curves.iter().position(|c| *c == cons.curve[k]).expect("listed") as u32;
        }
        let mut params = Params::zeroed();
        params.n_nodes = n as u32;
        params.n_elems = ne as u32;
        params.mode = mode;
        for (slot, c) in params.curves.iter_mut().zip(&curves) {
            *slot = match *c {
                Curve::Smooth345 { duration } => [0.0, duration as f32, 0.0, 0.0],
                Curve::Linear { duration } => [1.0, duration as f32, 0.0, 0.0],
                Curve::Constant => [2.0, 1.0, 0.0, 0.0],
            };
        }
        // Limits: every binding must fit in one storage binding; refuse otherwise (never truncate).
        let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
        let node_grid = grid(n, NODE_WG, max_dim);
        let p0 = (node_grid.0 * node_grid.1) as usize;
        let mut level_spec = Vec::new();
        let (mut src, mut count) = (0usize, p0);
        while count > 1 {
            let out = count.div_ceil(NODE_WG as usize);
            level_spec.push((src, count, src + count));
            src += count;
            count = out;
        }
        let partial_len = src + count;
        params.final_index = src as u32;
        let sizes = [
            ("element slots (3 f32 per element node)", 4 * 3 * model.incidence.slots.len() as u64),
            ("hex8 element data (40 f32 per element)", 4 * hpre.len() as u64),
            ("hex8_ps element data (92 f32 per element)", 4 * ppre.len() as u64),
            ("tet4 element data (16 f32 per element)", 4 * tpre.len() as u64),
            ("state (9 f32 per node)", 4 * 9 * n as u64),
            ("incidence list", 4 * (n as u64 + 1 + model.incidence.slots.len() as u64)),
            ("averaging incidence lists", 4 * avg_inc.len() as u64),
        ];
        let max_binding = gpu.limits.max_storage_buffer_binding_size;
        for (what, bytes) in sizes {
            if bytes > max_binding || bytes > gpu.limits.max_buffer_size {
                return Err(Error::one(Diagnostic::new(format!(
                    "the mesh is too large for the GPU adapter '{}': its {what} need {bytes} bytes, above the adapter's limit of {} bytes per storage binding (splitting into several bindings is not implemented)",
                    gpu.info.name, max_binding.min(gpu.limits.max_buffer_size)
                )).hint("use the CPU backend (--backend cpu) or a coarser mesh")));
            }
        }
        if gpu.limits.max_storage_buffers_per_shader_stage < 7 {
            return Err(Error::msg(format!(
                "the GPU adapter '{}' allows {} storage buffers per shader stage; the GPU backend needs 7 (8 with tet4_anp/tet4_ianp)",
                gpu.info.name, gpu.limits.max_storage_buffers_per_shader_stage
            )));
        }
        use wgpu::util::DeviceExt;
        use wgpu::BufferUsages as U;
        // A rejected buffer, shader or pipeline (e.g. a driver's shader compiler) becomes an error
        // naming it instead of wgpu's default panic.
        let scope = dev.push_error_scope(wgpu::ErrorFilter::Validation);
        let init = |label: &str, contents: &[u8], usage: U| {
            dev.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents, usage })
        };
        let empty = |label: &str, size: u64, usage: U| {
            dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: size.max(16),
                usage,
                mapped_at_creation: false,
            })
        };
        let params_buf = init("params", bytemuck::bytes_of(&params), U::UNIFORM | U::COPY_DST);
        // Empty arrays still get a 16-byte buffer (bindings must not be zero-sized).
        let data = |label: &str, v: &[u8]| {
            if v.is_empty() {
                empty(label, 16, U::STORAGE)
            } else {
                init(label, v, U::STORAGE)
            }
        };
        let hconn_buf = data("hex8 conn", bytemuck::cast_slice(&hconn));
        let hpre_buf = data("hex8 pre", bytemuck::cast_slice(&hpre));
        let pconn_buf = data("hex8_ps conn", bytemuck::cast_slice(&pconn));
        let ppre_buf = data("hex8_ps pre", bytemuck::cast_slice(&ppre));
        let tconn_buf = data("tet4 conn", bytemuck::cast_slice(&tconn));
        let tpre_buf = data("tet4 pre", bytemuck::cast_slice(&tpre));
        let inc_buf = init("incidence", bytemuck::cast_slice(&inc), U::STORAGE);
        let nodes_buf = init("nodes", bytemuck::cast_slice(&nodes), U::STORAGE | U::COPY_DST);
        let avg_inc_buf = data("average incidence", bytemuck::cast_slice(&avg_inc));
        let inv_volume_buf = data("average 1/V", bytemuck::cast_slice(&inv_volume));
        let values_buf = empty("average values", 4 * avg_values as u64, U::STORAGE);
        let nodal_buf = empty("average nodal", 4 * (n * model.averages.len()) as u64, U::STORAGE);
        let u_buf = empty("u", 4 * 9 * n as u64, U::STORAGE | U::COPY_DST | U::COPY_SRC);
        let slots_buf = empty("slots", 4 * 3 * model.incidence.slots.len() as u64, U::STORAGE);
        let force_buf = empty("force", 4 * 3 * n as u64, U::STORAGE | U::COPY_SRC);
        let partials_buf = empty("partials", 16 * partial_len as u64, U::STORAGE);
        let ctrl_buf = empty("ctrl", std::mem::size_of::<Ctrl>() as u64, U::STORAGE | U::COPY_DST | U::COPY_SRC);
        let staging =
            empty("staging", (4 * 6 * n as u64).max(std::mem::size_of::<Ctrl>() as u64), U::MAP_READ | U::COPY_DST);

        let gamma_rows: String = (0..4)
            .map(|al| {
                let row: Vec<String> = (0..8).map(|a| format!("{:.1}", crate::element::hex8::GAMMA[a][al])).collect();
                format!("array<f32, 8>({})", row.join(", "))
            })
            .collect::<Vec<_>>()
            .join(", ");
        let gamma = format!("const GAMMA_ROWS = array<array<f32, 8>, 4>({gamma_rows});\n");
        let pipeline = |label: &str, body: &str, entry: &str| {
            let src = format!("{COMMON}\n{gamma}\n{body}");
            let module = dev.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(Cow::Owned(src)),
            });
            dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(label),
                layout: None,
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        const HEX: usize = 0;
        const UPD: usize = 1;
        const RED: usize = 2;
        const CTL: usize = 3;
        const TET: usize = 4;
        const VAL: usize = 5;
        const NOD: usize = 6;
        const HPS: usize = 7;
        let pipelines = [
            pipeline("hex8", &format!("{HEX8_COMMON}\n{HEX8}"), "main"),
            pipeline("update", UPDATE, "main"),
            pipeline("reduce", REDUCE, "main"),
            pipeline("control", CONTROL, "main"),
            pipeline("tet4", TET4, "main"),
            pipeline("average values", AVERAGE, "values_main"),
            pipeline("average nodes", AVERAGE, "nodes_main"),
            pipeline("hex8_ps", &format!("{HEX8_COMMON}\n{HEX8_PS}"), "main"),
        ];
        let bind = |p: &wgpu::ComputePipeline, bufs: &[&wgpu::Buffer]| {
            let entries: Vec<wgpu::BindGroupEntry> = bufs
                .iter()
                .enumerate()
                .map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() })
                .collect();
            dev.create_bind_group(&wgpu::BindGroupDescriptor {
                label: None,
                layout: &p.get_bind_group_layout(0),
                entries: &entries,
            })
        };
        // Auto layouts hold only the bindings an entry point uses: the averaging entry points
        // bind their own subsets.
        let bind_at = |p: &wgpu::ComputePipeline, bufs: &[(u32, &wgpu::Buffer)]| {
            let entries: Vec<wgpu::BindGroupEntry> = bufs
                .iter()
                .map(|(i, b)| wgpu::BindGroupEntry { binding: *i, resource: b.as_entire_binding() })
                .collect();
            dev.create_bind_group(&wgpu::BindGroupDescriptor {
                label: None,
                layout: &p.get_bind_group_layout(0),
                entries: &entries,
            })
        };
        let uniform = |bu: &BlockU| init("block", bytemuck::bytes_of(bu), U::UNIFORM);
        let mut passes = Vec::new();
        // 1. Averages (ANP/IANP): element values, then the nodal fields.
        for (members, node_pass) in &avg_passes {
            for bu in members {
                let b = uniform(bu);
                let bg = bind_at(
                    &pipelines[VAL],
                    &[(0, &b), (1, &tconn_buf), (2, &tpre_buf), (3, &u_buf), (4, &values_buf)],
                );
                passes.push((VAL, bg, grid(bu.count as usize, FORCE_WG, max_dim)));
            }
            let b = uniform(node_pass);
            let bg = bind_at(
                &pipelines[NOD],
                &[(0, &b), (4, &values_buf), (5, &avg_inc_buf), (6, &nodal_buf), (7, &inv_volume_buf)],
            );
            passes.push((NOD, bg, grid(n, FORCE_WG, max_dim)));
        }
        // 2. Element forces, block by block.
        for (kernel, bu) in &blocks_u {
            let b = uniform(bu);
            let g = grid(bu.count as usize, FORCE_WG, max_dim);
            match kernel {
                ForceKernel::Tet4 => {
                    let bufs = [&b, &tconn_buf, &tpre_buf, &u_buf, &slots_buf, &ctrl_buf, &nodal_buf];
                    passes.push((TET, bind(&pipelines[TET], &bufs), g));
                }
                ForceKernel::Hex8 => {
                    let bufs = [&b, &hconn_buf, &hpre_buf, &u_buf, &slots_buf, &ctrl_buf];
                    passes.push((HEX, bind(&pipelines[HEX], &bufs), g));
                }
                ForceKernel::Hex8Ps => {
                    let bufs = [&b, &pconn_buf, &ppre_buf, &u_buf, &slots_buf, &ctrl_buf];
                    passes.push((HPS, bind(&pipelines[HPS], &bufs), g));
                }
            }
        }
        // 3. Gather and update, 4. the reduction levels, 5. the control step.
        let update_bg = bind(
            &pipelines[UPD],
            &[&params_buf, &slots_buf, &inc_buf, &u_buf, &nodes_buf, &partials_buf, &ctrl_buf, &force_buf],
        );
        passes.push((UPD, update_bg, node_grid));
        for &(src, count, dst) in &level_spec {
            let l = init("level", bytemuck::cast_slice(&[src as u32, count as u32, dst as u32, 0]), U::UNIFORM);
            let bg = bind(&pipelines[RED], &[&params_buf, &l, &partials_buf]);
            passes.push((RED, bg, (count.div_ceil(NODE_WG as usize) as u32, 1)));
        }
        let control_bg = bind(&pipelines[CTL], &[&params_buf, &partials_buf, &ctrl_buf]);
        passes.push((CTL, control_bg, (1, 1)));
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::msg(format!("the GPU adapter '{}' rejected the backend's setup: {e}", gpu.info.name)));
        }
        Ok(DeviceRun {
            gpu,
            n,
            params_buf,
            u_buf,
            nodes_buf,
            ctrl_buf,
            staging,
            pipelines,
            passes,
            params,
            host_f32: vec![0.0; 3 * n],
        })
    }

    fn write_params(&self) {
        self.gpu.queue.write_buffer(&self.params_buf, 0, bytemuck::bytes_of(&self.params));
    }

    fn write_ctrl(&self, c: &Ctrl) {
        self.gpu.queue.write_buffer(&self.ctrl_buf, 0, bytemuck::bytes_of(c));
    }

    /// Set the state to rest at `u`: hi = u (rounded), lo = the rounding error, Δu = 0.
    fn write_state(&mut self, u: &[[f64; 3]]) {
        let bytes = (3 * self.n * 4) as u64;
        for (o, v) in self.host_f32.chunks_exact_mut(3).zip(u) {
            o.copy_from_slice(&[v[0] as f32, v[1] as f32, v[2] as f32]);
        }
        self.gpu.queue.write_buffer(&self.u_buf, 0, bytemuck::cast_slice(&self.host_f32));
        for (o, v) in self.host_f32.chunks_exact_mut(3).zip(u) {
            o.copy_from_slice(&[0, 1, 2].map(|d| (v[d] - (v[d] as f32) as f64) as f32));
        }
        self.gpu.queue.write_buffer(&self.u_buf, bytes, bytemuck::cast_slice(&self.host_f32));
        self.stop_motion();
    }

    /// Δu := 0 (u^{n−1} = u^n: restart from rest).
    fn stop_motion(&self) {
        let bytes = (3 * self.n * 4) as u64;
        let mut enc = self.gpu.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("rest") });
        enc.clear_buffer(&self.u_buf, 2 * bytes, Some(bytes));
        self.gpu.queue.submit([enc.finish()]);
    }

    fn write_node_coef(&self, i: usize, coef: [f64; 4]) {
        self.gpu.queue.write_buffer(&self.nodes_buf, (48 * i) as u64, bytemuck::cast_slice(&f32x4(coef)));
    }

    /// Record and run `iterations` iterations (one submission).
    fn run_batch(&self, iterations: usize) {
        let mut enc = self.gpu.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("batch") });
        {
            let mut pass = enc
                .begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("iterations"), timestamp_writes: None });
            for _ in 0..iterations {
                for (p, bg, (x, y)) in &self.passes {
                    pass.set_pipeline(&self.pipelines[*p]);
                    pass.set_bind_group(0, bg, &[]);
                    pass.dispatch_workgroups(*x, *y, 1);
                }
            }
        }
        self.gpu.queue.submit([enc.finish()]);
    }

    /// Copy `bytes` from `src` at `offset` into the staging buffer, wait, and hand the bytes to `read`.
    fn read_back<R>(&self, src: &wgpu::Buffer, offset: u64, bytes: u64, read: impl FnOnce(&[u8]) -> R) -> R {
        let mut enc = self.gpu.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("read") });
        enc.copy_buffer_to_buffer(src, offset, &self.staging, 0, bytes);
        self.gpu.queue.submit([enc.finish()]);
        let slice = self.staging.slice(0..bytes);
        slice.map_async(wgpu::MapMode::Read, |r| r.expect("mapping the staging buffer"));
        self.gpu.device.poll(wgpu::PollType::wait_indefinitely()).expect("GPU device lost");
        let out = {
            let view = slice.get_mapped_range().expect("mapped range");
            read(&view)
        };
        self.staging.unmap();
        out
    }

    fn read_ctrl(&self) -> Ctrl {
        let size = std::mem::size_of::<Ctrl>() as u64;
        self.read_back(&self.ctrl_buf, 0, size, bytemuck::pod_read_unaligned)
    }

    /// The current displacement hi + lo into `out` (f64).
    fn read_u(&self, out: &mut [[f64; 3]]) {
        let bytes = (3 * self.n * 4) as u64;
        self.read_back(&self.u_buf, 0, 2 * bytes, |b| {
            let v: &[f32] = bytemuck::cast_slice(b);
            let (hi, lo) = v.split_at(3 * self.n);
            for ((o, h), l) in out.iter_mut().zip(hi.chunks_exact(3)).zip(lo.chunks_exact(3)) {
                *o = [0, 1, 2].map(|d| h[d] as f64 + l[d] as f64);
            }
        });
    }
}

fn initial_ctrl() -> Ctrl {
    Ctrl { bad: NO_ELEMENT, growth_total: 1.0, ..Default::default() }
}

/// The element the device flagged, as an element check for the CPU diagnosis: J recomputed on
/// the host in f64 from the device's displacement.
fn flagged_check(model: &Model, element: u32, u: &[[f64; 3]]) -> ElementCheck {
    let (j, _) = model.element_fields(u);
    let e = element as usize;
    let min_j = j.get(e).copied().unwrap_or(f64::NAN);
    ElementCheck {
        min_j: if min_j.is_nan() { f64::NEG_INFINITY } else { min_j },
        element: e,
        finite: min_j.is_finite(),
    }
}

/// TLED on the device: integrator::tled::run's algorithm (same Δt, coefficients, constraints,
/// energy check every `check_every` steps; the energy history has one sample per check, and
/// `history_every` is not used).
pub fn tled_run(gpu: &Gpu, model: &Model, params: &TledParams, progress: Option<Progress>) -> Result<TledResult> {
    if params.mass_scaling != 1.0 {
        return Err(Error::one(
            Diagnostic::new(format!(
                "solver.mass_scaling = {} is not implemented on the GPU backend",
                params.mass_scaling
            ))
            .hint("run on the CPU backend (--backend cpu), or remove solver.mass_scaling"),
        ));
    }
    let (dt0, dt_cr, dt_cr_element) = choose_dt(model, params)?;
    let steps = (params.end_time / dt0).ceil().max(1.0) as usize;
    let dt = params.end_time / steps as f64;
    let n = model.num_nodes();
    let alpha = params.damping;
    if let Some(i) = model.mass.iter().position(|&m| m.is_nan() || m <= 0.0) {
        return Err(Error::msg(format!("node {i} has no mass: it belongs to no element")));
    }
    let coef: Vec<[f64; 4]> = model
        .mass
        .iter()
        .map(|&m| {
            let a = 1.0 / (m / (dt * dt) + alpha * m / (2.0 * dt));
            let b = 2.0 * m * a / (dt * dt);
            let c = alpha * m * a / (2.0 * dt) - b / 2.0;
            // Increment form (update.wgsl): β = −C (B − 1 = −C exactly).
            [a, -c, 0.0, m]
        })
        .collect();
    let mut run = DeviceRun::new(gpu, model, 0, &coef)?;
    run.params.t_scale = dt as f32;
    run.params.damping = alpha as f32;
    run.write_params();
    let mut u = vec![[0.0; 3]; n];
    model.constraints.apply(0.0, &mut u);
    run.write_state(&u);
    run.write_ctrl(&initial_ctrl());
    let mut f = vec![[0.0; 3]; n];
    let mut ws = model.workspace();
    let check_every = params.check_every.max(1);
    // Energies below this are round-off, not motion. The device computes in f32: displacements
    // carry a round-off of f32::EPSILON of the coordinates, a strain round-off of up to ~100
    // f32::EPSILON on a mesh 100 elements across; the floor is the energy of that strain (the CPU
    // loop's, the energy of a strain of 3e-8, is below what f32 resolves).
    let strain_round_off = 100.0 * f32::EPSILON as f64;
    let energy_floor = 0.5
        * strain_round_off
        * strain_round_off
        * model.blocks.iter().map(|b| b.material().elastic.p_modulus() * b.reference_volume()).sum::<f64>();
    let mut history = Vec::new();
    let mut last = EnergySample::default();
    let mut ctrl = initial_ctrl();
    let mut progress = progress;
    let t0 = Instant::now();
    let mut step = 0usize;
    while step < steps {
        if crate::interrupt::requested() {
            return Err(Error::one(crate::interrupt::diagnostic(&format!("step {step} (GPU backend)"))));
        }
        let end = ((step / check_every + 1) * check_every).min(steps);
        run.run_batch(end - step);
        ctrl = run.read_ctrl();
        if ctrl.stop == STOP_BAD_ELEMENT {
            let at = ctrl.iter.saturating_sub(1) as usize;
            run.read_u(&mut u);
            let check = flagged_check(model, ctrl.bad, &u);
            let t = at as f64 * dt;
            return Err(Error::one(crate::integrator::diagnose(model, &check, at, t, dt, dt_cr)));
        }
        step = end;
        // Energy check at step s = end − 1, as the CPU loop does (there on u^s, here on
        // u^{s+1}: the device keeps only the latest state).
        let s = end - 1;
        run.read_u(&mut u);
        let en = model.energies_with(&u, &mut ws);
        let (kinetic, w_ext, d_damp) = (ctrl.kinetic as f64, ctrl.w_ext as f64, ctrl.d_damp as f64);
        last = EnergySample {
            step: s,
            time: s as f64 * dt,
            kinetic,
            strain: en.strain,
            hourglass: en.hourglass,
            external_work: w_ext,
            damping_dissipation: d_damp,
        };
        history.push(last);
        let stored = kinetic + en.strain;
        let input = (w_ext - d_damp).max(0.0);
        if !stored.is_finite() || stored > 10.0 * input + energy_floor {
            let (cause, fix) = crate::integrator::likely_cause(model, usize::MAX, dt, dt_cr);
            return Err(Error::one(
                Diagnostic::new(format!(
                    "run stopped at step {s} (t = {:.6e} s): energy grows without input (kinetic + strain = {stored:.3e} J against net work in {input:.3e} J): numerical instability; likely cause: {cause}",
                    s as f64 * dt
                ))
                .hint(fix),
            ));
        }
        if let Some(p) = progress.as_mut() {
            p(step as f64 / steps as f64, &format!("step {step}/{steps} (GPU)"));
        }
    }
    let loop_seconds = t0.elapsed().as_secs_f64();
    run.read_u(&mut u);
    let check = model.internal_forces_into(&u, &mut ws, &mut f);
    if !check.ok() {
        return Err(Error::one(crate::integrator::diagnose(model, &check, steps, params.end_time, dt, dt_cr)));
    }
    let en = model.energies_with(&u, &mut ws);
    let final_energy =
        EnergySample { step: steps, time: params.end_time, strain: en.strain, hourglass: en.hourglass, ..last };
    let reactions = model.reactions(&f);
    Ok(TledResult {
        status: Status::Completed,
        reactions,
        u,
        f_int: f,
        steps,
        dt,
        dt_cr,
        dt_cr_element,
        wall_seconds: loop_seconds,
        ns_per_element_step: loop_seconds * 1e9 / (steps as f64 * model.num_elements().max(1) as f64),
        final_energy,
        max_velocity: ctrl.vmax as f64,
        added_mass: 0.0,
        contact: None,
        history,
    })
}

/// DR on the device: integrator::dr::run's algorithm. Every iteration (forces, update,
/// ‖Δu‖∞ and Δu·Δu_old reductions, termination estimate, hold count, growth watchdog) runs on the
/// device; every `refresh_every` iterations the host reads u and does the refresh exactly as the
/// CPU loop (Rayleigh quotient from f64 forces of the device's u, fixed point, bound re-check),
/// then uploads the new α, β, estimate factor and any raised masses.
pub fn dr_run(gpu: &Gpu, model: &Model, params: &DrParams, progress: Option<Progress>) -> Result<DrResult> {
    let n = model.num_nodes();
    let cons = &model.constraints;
    let (dtau, load) = dr::load_schedule(model, params);
    let time_of = |k: usize| if load == 0 { f64::INFINITY } else { dtau * k as f64 };
    let mut u = vec![[0.0; 3]; n];
    let mut f = vec![[0.0; 3]; n];
    let mut u_k = vec![[0.0; 3]; n];
    let mut f_k = vec![[0.0; 3]; n];
    let mut f_w = vec![[0.0; 3]; n];
    let mut w = vec![[0.0; 3]; n];
    cons.apply(time_of(0), &mut u);
    let free: Vec<[f64; 3]> = cons
        .mask(n)
        .iter()
        .map(|m| [f64::from(u8::from(!m[0])), f64::from(u8::from(!m[1])), f64::from(u8::from(!m[2]))])
        .collect();
    let mut fm = FictitiousMass::new(model, &u, params.bound_factor)?;
    if let Some(i) = fm.mass.iter().position(|&m| m.is_nan() || m <= 0.0) {
        return Err(Error::msg(format!("node {i} has no mass: it belongs to no element")));
    }
    let am = fm.am;
    let mut mass = MassReport { physical: model.mass.iter().sum(), ..Default::default() };
    let mut ctl = dr::controller(params, am, load)?;
    // f32 forces: once the increments are their round-off, the window's quotient climbs (measured
    // on the column's DR, ε = 1e-7 m, one window per 100 iterations after it had settled at
    // 4.43 1/s²: 4.46, 4.51, 4.60, 4.83, 5.37, 7.36, 12.6, 29.7, 91.3, 353, 2,315, 21,066), and
    // with that A0 the run claimed convergence 8e-6 m from the f64 answer. Stop there instead
    // (Quotient::PrecisionFloor).
    ctl.precision_floor = Some(PRECISION_FLOOR_JUMP);
    let coef = |m: &[f64]| -> Vec<[f64; 4]> { m.iter().map(|&m| [1.0 / m, 0.0, 0.0, m]).collect() };
    let mut run = DeviceRun::new(gpu, model, 1, &coef(&fm.mass))?;
    run.params.t_scale = dtau as f32;
    run.params.load_now = u32::from(load == 0);
    run.params.load_iters = load as u32;
    run.params.tolerance = params.tolerance as f32;
    run.params.hold_needed = params.hold_iterations.max(1) as u32;
    run.write_state(&u);
    run.write_ctrl(&initial_ctrl());
    let mut mass_host = fm.mass.clone();
    let upload_mass = |run: &DeviceRun, fm: &FictitiousMass, host: &mut Vec<f64>| {
        for (i, (&m, h)) in fm.mass.iter().zip(host.iter_mut()).enumerate() {
            if m != *h {
                run.write_node_coef(i, [1.0 / m, 0.0, 0.0, m]);
                *h = m;
            }
        }
    };

    let mut ws = model.workspace();
    let mut history = Vec::with_capacity(params.max_iterations / params.refresh_every.max(1) + 2);
    let mut status = Status::NotConverged;
    let mut it = 0usize;
    let mut progress = progress;
    let mut estimate_after_load = f64::NAN;
    let t0 = Instant::now();
    while it < params.max_iterations {
        if ctl.refresh_due(it) {
            run.read_u(&mut u);
            let check = model.internal_forces_into(&u, &mut ws, &mut f);
            if !check.ok() {
                return Err(Error::one(dr::diagnose(model, &check, it, load, &mass)));
            }
            let quotient_raises = ctl.bound_exceeded;
            let raised_now =
                dr::refresh(model, &mut ctl, &mut fm, &mut mass, &u, &f, &u_k, &f_k, &free, &mut w, &mut f_w, &mut ws)?;
            upload_mass(&run, &fm, &mut mass_host);
            if ctl.bound_exceeded != quotient_raises {
                // A quotient above Am made the masses heavier: the policy restarts the hold
                // count (as on the CPU), and the device keeps it in its control block.
                let c = run.read_ctrl();
                run.write_ctrl(&Ctrl { hold: 0, ..c });
            }
            u_k.copy_from_slice(&u);
            f_k.copy_from_slice(&f);
            history.push(ctl.open_window(it, raised_now));
        }
        ctl.update_radius();
        run.params.alpha = ctl.alpha as f32;
        run.params.beta = ctl.beta as f32;
        run.params.est_factor = ctl.estimate_factor() as f32;
        run.params.settled = u32::from(ctl.settled());
        run.write_params();
        // The batch ends at the next refresh, at the end of the loading phase (for the progress
        // figure), or at the iteration limit.
        let mut end = ctl.next_refresh.min(params.max_iterations);
        if it < load && load < end {
            end = load;
        }
        if crate::interrupt::requested() {
            return Err(Error::one(crate::interrupt::diagnostic(&format!("DR iteration {it} (GPU backend)"))));
        }
        run.run_batch(end - it);
        let ctrl = run.read_ctrl();
        it = ctrl.iter as usize;
        ctl.device_batch(ctrl.max_du as f64, ctrl.estimate as f64);
        let estimate = ctl.estimate;
        if it == load.max(1) || (estimate_after_load.is_nan() && it >= load.max(1)) {
            estimate_after_load = estimate;
        }
        match ctrl.stop {
            0 => {}
            STOP_CONVERGED => {
                status = Status::Converged;
                break;
            }
            STOP_WATCHDOG => {
                let factor = ctl.watchdog(ctrl.ratio as f64, it);
                fm.scale(model, factor);
                upload_mass(&run, &fm, &mut mass_host);
                mass.global_raises += 1;
                // Restart from rest: u^{n−1} := u^n.
                run.stop_motion();
                run.write_ctrl(&Ctrl { stop: 0, hold: 0, growth_run: 0, growth_total: 1.0, bad: NO_ELEMENT, ..ctrl });
            }
            STOP_BAD_ELEMENT | STOP_ESTIMATE => {
                let at = it.saturating_sub(1);
                run.read_u(&mut u);
                let check = if ctrl.stop == STOP_BAD_ELEMENT {
                    flagged_check(model, ctrl.bad, &u)
                } else {
                    ElementCheck { min_j: f64::NAN, element: usize::MAX, finite: false }
                };
                return Err(Error::one(dr::diagnose(model, &check, at, load, &mass)));
            }
            other => return Err(Error::msg(format!("GPU backend: unexpected stop code {other}"))),
        }
        if let Some(p) = progress.as_mut() {
            let frac = if it < load {
                0.2 * it as f64 / load as f64
            } else if estimate_after_load > params.tolerance && estimate > 0.0 {
                let done = (estimate_after_load / estimate).ln() / (estimate_after_load / params.tolerance).ln();
                0.2 + 0.8 * done.clamp(0.0, 1.0)
            } else {
                0.99
            };
            p(frac, &format!("iteration {it}, error estimate {estimate:.2e} m (ε = {:.1e}) (GPU)", params.tolerance));
        }
    }
    let loop_seconds = t0.elapsed().as_secs_f64();
    let iterations = it;
    history.push(ctl.sample(iterations, 0));
    run.read_u(&mut u);
    let check = model.internal_forces_into(&u, &mut ws, &mut f);
    if !check.ok() {
        return Err(Error::one(dr::diagnose(model, &check, iterations, load, &mass)));
    }
    if let Some(bad) = dr::corner_inversion(model, &u) {
        return Err(Error::one(dr::diagnose_at(model, &bad, iterations, load, &mass, Some(&u))));
    }
    mass.fictitious = fm.mass.iter().sum();
    let reactions = model.reactions(&f);
    Ok(DrResult {
        contact: None,
        status,
        u,
        f_int: f,
        reactions,
        iterations,
        error_estimate: ctl.estimate,
        max_du: ctl.max_du,
        am,
        a0: ctl.a0,
        rho: ctl.rho,
        rho_c: ctl.rho_c,
        rho_inf: ctl.rho_inf,
        load_iterations: load,
        history,
        mass,
        wall_seconds: loop_seconds,
        ns_per_element_iteration: loop_seconds * 1e9 / (iterations.max(1) as f64 * model.num_elements().max(1) as f64),
    })
}
