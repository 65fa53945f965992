// Instanced, shaded meshes of the 3D viewport: bones (unit cylinders) and joints (unit spheres),
// one instance per bone or joint: its model matrix and its person's colour.

struct Globals {
    view_proj: mat4x4<f32>,
    // towards the light, world space (a headlight above the eye)
    light: vec4<f32>,
};
@group(0) @binding(0) var<uniform> g: Globals;

struct VertexIn {
    @location(0) pos: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) m0: vec4<f32>,
    @location(3) m1: vec4<f32>,
    @location(4) m2: vec4<f32>,
    @location(5) m3: vec4<f32>,
    @location(6) colour: vec4<f32>,
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) normal: vec3<f32>,
    @location(1) colour: vec4<f32>,
};

@vertex
fn vs(v: VertexIn) -> VertexOut {
    let m = mat4x4<f32>(v.m0, v.m1, v.m2, v.m3);
    // M = R·S, so the normal matrix (M⁻¹)ᵀ = R·S⁻¹ = M·S⁻²
    let s = vec3<f32>(length(v.m0.xyz), length(v.m1.xyz), length(v.m2.xyz));
    var out: VertexOut;
    out.clip = g.view_proj * (m * vec4<f32>(v.pos, 1.0));
    out.normal = normalize((m * vec4<f32>(v.normal / (s * s), 0.0)).xyz);
    out.colour = v.colour;
    return out;
}

@fragment
fn fs(v: VertexOut) -> @location(0) vec4<f32> {
    let diffuse = max(dot(normalize(v.normal), g.light.xyz), 0.0);
    return vec4<f32>(v.colour.rgb * (0.35 + 0.65 * diffuse), 1.0);
}
