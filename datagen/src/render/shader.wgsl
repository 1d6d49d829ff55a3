// phasebench renderer: per-pixel Lambert + Blinn-Phong lighting, procedural surface patterns.

struct Shot {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,
    light_dir: vec4<f32>,    // xyz: unit vector towards the light
    light_color: vec4<f32>,  // rgb: colour x intensity
    ambient: vec4<f32>,      // rgb
    floor_a: vec4<f32>,
    floor_b: vec4<f32>,
    floor_params: vec4<f32>, // x: pattern, y: scale (m)
    bg_a: vec4<f32>,
    bg_b: vec4<f32>,
    bg_params: vec4<f32>,
};

@group(0) @binding(0) var<uniform> shot: Shot;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
};

struct InstanceIn {
    @location(2) m0: vec4<f32>,
    @location(3) m1: vec4<f32>,
    @location(4) m2: vec4<f32>,
    @location(5) m3: vec4<f32>,
    @location(6) n0: vec4<f32>,  // w: material (0 lit colour, 1 floor pattern, 2 background pattern)
    @location(7) n1: vec4<f32>,
    @location(8) n2: vec4<f32>,
    @location(9) color: vec4<f32>,
};

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
    @location(3) @interpolate(flat) material: u32,
};

@vertex
fn vs_main(v: VertexIn, i: InstanceIn) -> VsOut {
    let model = mat4x4<f32>(i.m0, i.m1, i.m2, i.m3);
    let normal_matrix = mat3x3<f32>(i.n0.xyz, i.n1.xyz, i.n2.xyz);
    let world = model * vec4<f32>(v.position, 1.0);
    var out: VsOut;
    out.clip = shot.view_proj * world;
    out.world = world.xyz;
    out.normal = normal_matrix * v.normal;
    out.color = i.color;
    out.material = u32(i.n0.w + 0.5);
    return out;
}

fn hash(p: vec2<f32>) -> f32 {
    return fract(sin(dot(p, vec2<f32>(127.1, 311.7))) * 43758.5453);
}

fn value_noise(p: vec2<f32>) -> f32 {
    let i = floor(p);
    let f = fract(p);
    let u = f * f * (3.0 - 2.0 * f);
    let a = hash(i);
    let b = hash(i + vec2<f32>(1.0, 0.0));
    let c = hash(i + vec2<f32>(0.0, 1.0));
    let d = hash(i + vec2<f32>(1.0, 1.0));
    return mix(mix(a, b, u.x), mix(c, d, u.x), u.y);
}

// Mix factor in [0, 1] between a surface's two colours at planar coordinates p.
fn pattern(kind: f32, p: vec2<f32>, scale: f32) -> f32 {
    let q = p / scale;
    if kind < 0.5 {          // solid
        return 0.0;
    } else if kind < 1.5 {   // checker
        return f32((i32(floor(q.x)) + i32(floor(q.y))) & 1);
    } else if kind < 2.5 {   // stripes
        return step(0.5, fract((q.x + q.y) * 0.5));
    } else if kind < 3.5 {   // noise (two octaves)
        return clamp(0.65 * value_noise(q * 2.0) + 0.35 * value_noise(q * 5.0), 0.0, 1.0);
    } else if kind < 4.5 {   // rings (out-of-distribution only)
        return step(0.5, fract(length(q)));
    } else {                 // dots (out-of-distribution only)
        return step(length(fract(q) - vec2<f32>(0.5)), 0.3);
    }
}

@fragment
fn fs_main(in: VsOut, @builtin(front_facing) front: bool) -> @location(0) vec4<f32> {
    var n = normalize(in.normal);
    if !front {
        n = -n;
    }
    var base = in.color.rgb;
    var shininess = 1.0;
    if in.material == 1u {
        base = mix(shot.floor_a.rgb, shot.floor_b.rgb, pattern(shot.floor_params.x, in.world.xy, shot.floor_params.y));
        shininess = 0.0;
    } else if in.material == 2u {
        let p = vec2<f32>(in.world.x + in.world.y, in.world.z);
        base = mix(shot.bg_a.rgb, shot.bg_b.rgb, pattern(shot.bg_params.x, p, shot.bg_params.y));
        shininess = 0.0;
    }
    let l = shot.light_dir.xyz;
    let v = normalize(shot.eye.xyz - in.world);
    let h = normalize(l + v);
    let diffuse = max(dot(n, l), 0.0);
    let specular = shininess * 0.25 * pow(max(dot(n, h), 0.0), 32.0) * step(0.0, dot(n, l));
    let rgb = base * (shot.ambient.rgb + diffuse * shot.light_color.rgb) + specular * shot.light_color.rgb;
    return vec4<f32>(clamp(rgb, vec3<f32>(0.0), vec3<f32>(1.0)), in.color.a);
}
