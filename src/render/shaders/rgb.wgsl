// RGB pass: flat Lambert + ambient with a per-face normal turned towards the
// camera (two-sided, since real meshes are not consistently wound), times the
// material colour and texture. Alpha 0 marks background for compositing.

@group(1) @binding(0) var tex: texture_2d<f32>;
@group(1) @binding(1) var samp: sampler;

struct VOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) @interpolate(flat) color: vec3<f32>,
    @location(1) @interpolate(flat) shade: f32,
    @location(2) uv: vec2<f32>,
};

@vertex
fn vs_main(
    @location(0) p: vec3<f32>,
    @location(1) n: vec3<f32>,
    @location(2) uv: vec2<f32>,
    @location(3) color: vec3<f32>,
) -> VOut {
    let pc = to_cam(p);
    var nc = rotate(n);
    // n . p is constant over a plane, so every vertex of a face flips alike.
    if (dot(nc, pc) > 0.0) {
        nc = -nc;
    }
    var out: VOut;
    out.pos = to_clip(pc);
    out.color = color;
    out.shade = cam.shade.x + cam.shade.y * max(dot(nc, cam.light.xyz), 0.0);
    // OBJ v = 0 is the bottom row; textures are uploaded top row first.
    out.uv = vec2<f32>(uv.x, 1.0 - uv.y);
    return out;
}

@fragment
fn fs_main(in: VOut) -> @location(0) vec4<f32> {
    let t = textureSampleLevel(tex, samp, in.uv, 0.0).rgb;
    return vec4<f32>(clamp(in.color * t * in.shade, vec3<f32>(0.0), vec3<f32>(1.0)), 1.0);
}
