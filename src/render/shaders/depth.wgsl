// Depth pass: writes linear camera z as the bits of an f32 into an R32Uint
// target (renderable on Vulkan and GL alike); 0 = background.

struct VOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) z: f32,
};

@vertex
fn vs_main(@location(0) p: vec3<f32>) -> VOut {
    let pc = to_cam(p);
    var out: VOut;
    out.pos = to_clip(pc);
    out.z = pc.z;
    return out;
}

@fragment
fn fs_main(in: VOut) -> @location(0) u32 {
    return bitcast<u32>(in.z);
}
