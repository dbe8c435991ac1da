// render_mesh.wgsl: the wgpu backend of econ-render. Rasterizes a mesh (one vertex per
// triangle corner) into world-frame unit normals, a depth value and the triangle index per
// pixel, with the same projection as the CPU rasterizer (econ_render::view::ScreenMap).

struct ViewUniform {
    right: vec4<f32>,
    up: vec4<f32>,
    toward: vec4<f32>,
    depth_axis: vec4<f32>,
    // NDC = k·x' + o per axis: (kx, ox, ky, oy).
    ndc: vec4<f32>,
    // Orthographic: (closeness_max, 1/(closeness_max − closeness_min), 0, _).
    // Perspective: (1/near, 1/(1/near − 1/far), 1, _).
    depth_range: vec4<f32>,
};

@group(0) @binding(0) var<uniform> view: ViewUniform;

struct CornerIn {
    @location(0) position_in_world: vec3<f32>,
    @location(1) normal_in_world: vec3<f32>,
    @location(2) face: u32,
};

struct CornerOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) normal_in_world: vec3<f32>,
    @location(1) depth: f32,
    @location(2) @interpolate(flat) face: u32,
};

@vertex
fn vs_main(corner: CornerIn) -> CornerOut {
    let p = corner.position_in_world;
    let r = dot(view.right.xyz, p);
    let u = dot(view.up.xyz, p);
    let t = dot(view.toward.xyz, p);
    var out: CornerOut;
    if (view.depth_range.z > 0.5) {
        // Perspective: camera z; clip = NDC·w with w = z_c gives perspective-correct varyings.
        let z_c = -t;
        let depth01_times_w = (z_c * view.depth_range.x - 1.0) * view.depth_range.y;
        out.clip = vec4<f32>(view.ndc.x * r + view.ndc.y * z_c, view.ndc.z * (-u) + view.ndc.w * z_c, depth01_times_w, z_c);
        out.depth = z_c;
    } else {
        // Orthographic: nearer (larger closeness t) maps to smaller depth.
        let depth01 = (view.depth_range.x - t) * view.depth_range.y;
        out.clip = vec4<f32>(view.ndc.x * r + view.ndc.y, view.ndc.z * u + view.ndc.w, depth01, 1.0);
        out.depth = dot(view.depth_axis.xyz, p);
    }
    out.normal_in_world = corner.normal_in_world;
    out.face = corner.face;
    return out;
}

struct PixelOut {
    @location(0) normal_and_depth: vec4<f32>,
    @location(1) face: u32,
};

@fragment
fn fs_main(in: CornerOut) -> PixelOut {
    var n = in.normal_in_world;
    let len = length(n);
    if (len > 0.0) {
        n = n / len;
    }
    var out: PixelOut;
    out.normal_and_depth = vec4<f32>(n, in.depth);
    out.face = in.face;
    return out;
}
