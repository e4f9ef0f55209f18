#version 330 core
// fapstream skin fragment shader: directional lights, lit in linear space, gamma-encoded.
//
// Diffuse: wrapped Lambert per colour channel, a cheap stand-in for subsurface scattering: light reaches
// past the terminator by look.wrap (red furthest), so shadow edges are soft and warm instead of grey.
// Specular: the lean shader's energy-normalised Blinn-Phong with Schlick Fresnel, scaled per part by
// look.specular (soft on skin and lips, strong on the glossy eyes). Ambient: a sky/ground hemisphere about
// the camera's up. Baked ambient occlusion (frag_ao, mixed in by look.ao) darkens the ambient fully and the
// direct light partly (there are no shadow maps: creases, nostrils and the mouth's inside would otherwise
// be lit straight through). A soft shoulder instead of a hard clip keeps highlights from flattening.
// A glint part (look.glint = 1: the cornea) puts out only its highlight, as white with that much alpha,
// blended over the iris behind it.

struct DirectionalLight {
    vec3 color;
    float intensity;
    vec3 direction;
    float wrap;  // 0: plain Lambert, 1: the part's wrapped diffuse (render/lights.py)
};

struct Material {
    vec3 emissive_factor;
    vec4 base_color_factor;
    float metallic_factor;
    float roughness_factor;
};

// per part (LeanRenderer binds one set per primitive, from render/materials.py)
struct Look {
    vec3 wrap;        // per-channel diffuse wrap, 0 = Lambert
    vec3 wrap_norm;   // 1 / (1 + wrap)
    float specular;   // specular lobe scale
    float ao;         // how much the baked occlusion darkens this part, 0..1
    float glint;      // 1: draw the highlight alone (alpha-blended), 0: the whole surface
};

uniform Material material;
uniform Look look;
uniform DirectionalLight directional_lights[MAX_DIRECTIONAL_LIGHTS];
uniform vec3 cam_pos;
uniform vec3 ambient_up;      // the camera's up, in world axes
uniform vec3 ambient_sky;     // linear ambient from above ...
uniform vec3 ambient_ground;  // ... and from below

in vec3 frag_position;
in vec3 frag_normal;
in float frag_ao;

out vec4 frag_color;

const float PI = 3.141592653589793;
const float DIRECT_AO = 0.7;   // share of the occlusion that also dims the direct lights
const float SHOULDER = 0.8;    // linear values above this roll off smoothly towards 1

void main()
{
    vec3 n = normalize(frag_normal);
    vec3 v = normalize(cam_pos - frag_position);
    vec3 albedo = material.base_color_factor.rgb;
    float r = clamp(material.roughness_factor, 0.04, 1.0);
    float a = r * r;
    float shininess = max(2.0 / (a * a) - 2.0, 1.0);
    float spec_scale = look.specular * (shininess + 8.0) / (8.0 * PI);
    vec3 c_diff = albedo * (0.96 / PI);

    float ao = mix(1.0, frag_ao, look.ao);
    float direct = mix(1.0, ao, DIRECT_AO);
    vec3 color = albedo * mix(ambient_ground, ambient_sky, 0.5 + 0.5 * dot(n, ambient_up)) * ao;
    vec3 diffuse = vec3(0.0);
    vec3 specular = vec3(0.0);
    for (int i = 0; i < MAX_DIRECTIONAL_LIGHTS; i++) {
        vec3 l = -directional_lights[i].direction;
        float nl = dot(n, l);
        vec3 h = normalize(l + v);
        float nh = max(dot(n, h), 0.0);
        float x = 1.0 - max(dot(v, h), 0.0);
        float x2 = x * x;
        float F = 0.04 + 0.96 * (x2 * x2 * x);
        vec3 radiance = directional_lights[i].intensity * directional_lights[i].color;
        vec3 wrapped = clamp((nl + look.wrap) * look.wrap_norm, 0.0, 1.0);
        diffuse += radiance * (mix(vec3(max(nl, 0.0)), wrapped, directional_lights[i].wrap) * (1.0 - F));
        // pow(nh, s) as exp(s (nh - 1)), the spherical-Gaussian form: the same lobe, one exp2 instead of a pow
        specular += radiance * (max(nl, 0.0) * F * exp2((shininess * 1.442695) * (nh - 1.0)));
    }
    vec3 highlight = (direct * spec_scale) * specular;
    color += direct * c_diff * diffuse + highlight;
    // soft shoulder: identity below SHOULDER, then an asymptote at 1 with a matching slope
    vec3 t = max(color - SHOULDER, 0.0) / (1.0 - SHOULDER);
    color = min(color, vec3(SHOULDER)) + (1.0 - SHOULDER) * t / (1.0 + t);
    // gamma 1/2.2 from square roots, which are far cheaper than a pow: within 0.53/255 of it over 0..1, 1 at 1
    vec3 root = sqrt(color);
    vec3 encoded = 0.9998 * root - 0.0722 * color + 0.0724 * sqrt(root);
    float glint_alpha = clamp(max(highlight.r, max(highlight.g, highlight.b)), 0.0, 1.0);
    frag_color = vec4(mix(encoded, vec3(1.0), look.glint), mix(1.0, glint_alpha, look.glint));
}
