#version 330 core
// fapstream skin vertex shader: the lean shader's transform (mesh.vert) plus the baked ambient occlusion,
// which arrives in COLOR_0's red channel (render/ao.py; the renderer's upload rows are position, normal,
// COLOR_0). The renderer never draws instanced, so inst_m is the identity and the model matrix is M alone.

layout(location = 0) in vec3 position;
layout(location = NORMAL_LOC) in vec3 normal;
layout(location = COLOR_0_LOC) in vec4 color_0;
layout(location = INST_M_LOC) in mat4 inst_m;

uniform mat4 M;
uniform mat4 V;
uniform mat4 P;

out vec3 frag_position;
out vec3 frag_normal;
out float frag_ao;

void main()
{
    vec4 world = M * vec4(position, 1.0);
    gl_Position = P * (V * world);
    frag_position = world.xyz;
    frag_normal = mat3(M) * normal;
    frag_ao = color_0.r;
}
