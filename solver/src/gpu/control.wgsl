// One thread: the scalar loop logic of one iteration, on the reduced values (integrator::tled
// energy bookkeeping; integrator::dr termination estimate, hold count and growth watchdog).
// Sets ctrl.stop so that the remaining iterations of the batch do nothing.

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> partials: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> ctrl: Ctrl;

@compute @workgroup_size(1)
fn main() {
    if (ctrl.stop != 0u) {
        return;
    }
    let r = partials[P.final_index];
    let iter = ctrl.iter;
    if (P.mode == 0u) {
        let dt = P.t_scale;
        let inv = 1.0 / (4.0 * dt * dt);
        let kinetic = 0.5 * r.x * inv;
        ctrl.kinetic = kinetic;
        ctrl.vmax = sqrt(r.y * inv);
        // Compensated (Kahan) sums: ~10⁴–10⁶ small increments in f32.
        let yw = r.z - ctrl.w_ext_c;
        let tw = ctrl.w_ext + yw;
        ctrl.w_ext_c = (tw - ctrl.w_ext) - yw;
        ctrl.w_ext = tw;
        let yd = P.damping * 2.0 * kinetic * dt - ctrl.d_damp_c;
        let td = ctrl.d_damp + yd;
        ctrl.d_damp_c = (td - ctrl.d_damp) - yd;
        ctrl.d_damp = td;
        ctrl.iter = iter + 1u;
    } else {
        let max_du = r.x;
        let dot = r.y;
        var prev = ctrl.max_du;
        if (iter == 0u) {
            prev = 0.0;
        }
        ctrl.prev_max_du = prev;
        ctrl.max_du = max_du;
        ctrl.dot = dot;
        let iterations = iter + 1u;
        let estimate = P.est_factor * max_du;
        ctrl.estimate = estimate;
        ctrl.iter = iterations;
        if (!is_finite(estimate)) {
            ctrl.stop = 5u;
        } else {
            if (P.settled != 0u && iterations >= P.load_iters) {
                if (estimate < P.tolerance) {
                    ctrl.hold = ctrl.hold + 1u;
                } else {
                    ctrl.hold = 0u;
                }
            }
            var ratio = 0.0;
            if (prev > 0.0) {
                ratio = max_du / prev;
            }
            ctrl.ratio = ratio;
            if (ratio > 1.2 && dot < 0.0) {
                ctrl.growth_run = ctrl.growth_run + 1u;
                ctrl.growth_total = ctrl.growth_total * ratio;
            } else {
                ctrl.growth_run = 0u;
                ctrl.growth_total = 1.0;
            }
            if (ctrl.growth_run >= 3u && ctrl.growth_total > 100.0) {
                ctrl.stop = 3u;
            } else if (ctrl.hold >= P.hold_needed) {
                ctrl.stop = 2u;
            }
        }
    }
    if (ctrl.bad != 0xffffffffu) {
        ctrl.stop = 4u;
    }
}
