// One level of the partial-reduction tree: workgroup w combines entries
// [src + 256 w, src + 256 w + 256) ∩ [src, src + count) into dst + w. Fixed-size loops only.

struct Level {
    src: u32,
    count: u32,
    dst: u32,
    _pad: u32,
};

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<uniform> L: Level;
@group(0) @binding(2) var<storage, read_write> partials: array<vec4<f32>>;

var<workgroup> red: array<vec4<f32>, 256>;

fn combine(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    if (P.mode == 0u) {
        return vec4<f32>(a.x + b.x, max(a.y, b.y), a.z + b.z, 0.0);
    }
    return vec4<f32>(max(a.x, b.x), a.y + b.y, 0.0, 0.0);
}

@compute @workgroup_size(256)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let k = 256u * wid.x + lid;
    var r = vec4<f32>(0.0);
    if (k < L.count) {
        r = partials[L.src + k];
    }
    red[lid] = r;
    workgroupBarrier();
    for (var w = 128u; w > 0u; w = w / 2u) {
        if (lid < w) {
            red[lid] = combine(red[lid], red[lid + w]);
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        partials[L.dst + wid.x] = red[0];
    }
}
