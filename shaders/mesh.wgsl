// The labelled mesh: flat-shaded triangles coloured by class, lit by a headlight (key), a
// sky/ground hemisphere (fill) and a Blinn-Phong highlight; two-sided so walls and the
// inside of clipped parts read as well as the outer surface.

struct Frame {
    view_proj: mat4x4<f32>,
    // xyz: camera position (world mm).
    eye: vec4<f32>,
    // A fragment is cut away where dot(clip.xyz, p) + clip.w > 0; clip.xyz = 0 disables it.
    clip: vec4<f32>,
    // x: opacity of part faces (1, or less in x-ray mode); y: 1 when the target is not sRGB
    // and the shader must encode; z: wall emphasis.
    params: vec4<f32>,
};

// Per class: linear RGB and a flag (0 hidden, 1 visible part, 2 visible wall).
struct Classes {
    colour: array<vec4<f32>, 64>,
};

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var<uniform> classes: Classes;

struct VertexOut {
    @builtin(position) clip_position: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) @interpolate(flat) class_id: u32,
};

@vertex
fn vs_main(
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) class_id: u32,
) -> VertexOut {
    var out: VertexOut;
    out.clip_position = frame.view_proj * vec4<f32>(position, 1.0);
    out.world = position;
    out.normal = normal;
    out.class_id = class_id;
    return out;
}

fn srgb_encode(c: vec3<f32>) -> vec3<f32> {
    let lo = c * 12.92;
    let hi = 1.055 * pow(c, vec3<f32>(1.0 / 2.4)) - 0.055;
    return select(hi, lo, c <= vec3<f32>(0.0031308));
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    let entry = classes.colour[min(in.class_id, 63u)];
    if (entry.w < 0.5) {
        discard;
    }
    if (dot(frame.clip.xyz, frame.clip.xyz) > 0.0 && dot(frame.clip.xyz, in.world) + frame.clip.w > 0.0) {
        discard;
    }
    let is_wall = entry.w > 1.5;
    let to_eye = normalize(frame.eye.xyz - in.world);
    var n = normalize(in.normal);
    if (dot(n, to_eye) < 0.0) {
        n = -n;
    }
    var base = entry.rgb;
    if (is_wall) {
        base = mix(base, vec3<f32>(1.0), 0.25 * frame.params.z);
    }
    let key = max(dot(n, to_eye), 0.0);
    let sky = 0.5 + 0.5 * n.z; // superior is up
    let fill = mix(vec3<f32>(0.10, 0.09, 0.08), vec3<f32>(0.22, 0.24, 0.28), sky);
    let half_vector = normalize(to_eye + vec3<f32>(0.0, 0.0, 0.3));
    let spec = pow(max(dot(n, half_vector), 0.0), 48.0) * 0.25;
    var lit = base * (0.72 * key + fill) + vec3<f32>(spec);
    lit = clamp(lit, vec3<f32>(0.0), vec3<f32>(1.0));
    if (frame.params.y > 0.5) {
        lit = srgb_encode(lit);
    }
    let alpha = select(frame.params.x, 1.0, is_wall);
    return vec4<f32>(lit, alpha);
}
