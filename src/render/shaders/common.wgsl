// Per-camera uniforms shared by the depth and RGB shaders (one 256-byte
// slot per camera, selected with a dynamic offset).
struct Cam {
    // Rows of the object-to-camera rotation R; .w holds t (x_cam = R x + t).
    r0: vec4<f32>,
    r1: vec4<f32>,
    r2: vec4<f32>,
    // (2fx/W, 2cx/W - 1, -2fy/H, 1 - 2cy/H): camera frame -> clip x/y with w = z.
    proj: vec4<f32>,
    // (near, far, far/(far-near), 0): clip z in [0, w] for z in [near, far].
    clipz: vec4<f32>,
    // Unit direction towards the light in the camera frame.
    light: vec4<f32>,
    // (ambient, diffuse, 0, 0).
    shade: vec4<f32>,
};

@group(0) @binding(0) var<uniform> cam: Cam;

fn to_cam(p: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(
        dot(cam.r0.xyz, p) + cam.r0.w,
        dot(cam.r1.xyz, p) + cam.r1.w,
        dot(cam.r2.xyz, p) + cam.r2.w,
    );
}

fn rotate(n: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(cam.r0.xyz, n), dot(cam.r1.xyz, n), dot(cam.r2.xyz, n));
}

// Pixel u = fx x/z + cx maps to NDC x = 2u/W - 1; v (down) to NDC y = 1 - 2v/H.
fn to_clip(pc: vec3<f32>) -> vec4<f32> {
    return vec4<f32>(
        cam.proj.x * pc.x + cam.proj.y * pc.z,
        cam.proj.z * pc.y + cam.proj.w * pc.z,
        cam.clipz.z * (pc.z - cam.clipz.x),
        pc.z,
    );
}
