#version 330 core
// fapstream lean fragment shader: directional lights only, energy-normalised Blinn-Phong with Schlick
// Fresnel, lit in linear space and gamma-encoded like pyrender's PBR shader. On llvmpipe the fragment
// stage is most of a frame, and this costs a fraction of pyrender's Cook-Torrance loop.

struct DirectionalLight {
    vec3 color;
    float intensity;
    vec3 direction;
};

struct Material {
    vec3 emissive_factor;
    vec4 base_color_factor;
    float metallic_factor;
    float roughness_factor;
};

uniform Material material;
uniform DirectionalLight directional_lights[MAX_DIRECTIONAL_LIGHTS];
uniform vec3 cam_pos;
uniform vec3 ambient_light;

in vec3 frag_position;
in vec3 frag_normal;

out vec4 frag_color;

const float PI = 3.141592653589793;

void main()
{
    vec3 n = normalize(frag_normal);
    vec3 v = normalize(cam_pos - frag_position);
    vec3 albedo = material.base_color_factor.rgb;
    float metallic = clamp(material.metallic_factor, 0.0, 1.0);
    float r = clamp(material.roughness_factor, 0.04, 1.0);
    float a = r * r;
    // Blinn-Phong exponent matching a GGX lobe of roughness r, and its energy normalisation
    float shininess = max(2.0 / (a * a) - 2.0, 1.0);
    float spec_norm = (shininess + 8.0) / (8.0 * PI);
    vec3 f0 = mix(vec3(0.04), albedo, metallic);
    vec3 c_diff = albedo * (0.96 * (1.0 - metallic) / PI);

    vec3 color = albedo * ambient_light + material.emissive_factor;
    // MAX_DIRECTIONAL_LIGHTS is the scene's light count (set by LeanRenderer), so this loop has a
    // constant bound and unrolls; branch-free, since SIMD lanes would run both sides of an if anyway
    for (int i = 0; i < MAX_DIRECTIONAL_LIGHTS; i++) {
        vec3 l = -directional_lights[i].direction;  // unit length: pyrender sends a pose axis
        float nl = max(dot(n, l), 0.0);
        vec3 h = normalize(l + v);
        float nh = max(dot(n, h), 0.0);
        float x = 1.0 - max(dot(v, h), 0.0);
        float x2 = x * x;
        vec3 F = f0 + (1.0 - f0) * (x2 * x2 * x);
        vec3 radiance = directional_lights[i].intensity * directional_lights[i].color;
        color += nl * radiance * ((1.0 - F) * c_diff + F * (spec_norm * pow(nh, shininess)));
    }
    frag_color = vec4(pow(clamp(color, 0.0, 1.0), vec3(1.0 / 2.2)), 1.0);
}
