#include "render/osmesa/osmesa_backend.h"

// GL_GLEXT_PROTOTYPES is a compile definition of tide_render: libOSMesa exports every core
// entry point, so no loader is needed.
#include <GL/osmesa.h>
// osmesa.h includes GL/gl.h, which pulls in glext.h with the 4.5 prototypes.

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "core/error.h"
#include "core/parallel.h"

namespace tide::render {
namespace {

using Mat4 = Eigen::Matrix4f;
using V3 = Eigen::Vector3f;

static_assert(sizeof(Vec3f) == 3 * sizeof(float), "Vec3f arrays are uploaded as packed floats");
static_assert(sizeof(Tri) == 3 * sizeof(GLuint), "Tri arrays are uploaded as packed indices");

constexpr int kMaxLights = 8;  // must match kMaxLights in kLitFragment
// Resolution-independent, so a 320x180 test image has the same shadows as a 1080p frame.
constexpr int kShadowMapSize = 2048;
// Widest light frustum: a light inside the scene gets an 160-degree cone, not a cube map.
constexpr float kMaxShadowHalfAngle = 80.0f * float(M_PI) / 180.0f;

// ---------------------------------------------------------------------------------------------
// Errors

const char* gl_error_name(GLenum e) {
    switch (e) {
        case GL_INVALID_ENUM:
            return "GL_INVALID_ENUM";
        case GL_INVALID_VALUE:
            return "GL_INVALID_VALUE";
        case GL_INVALID_OPERATION:
            return "GL_INVALID_OPERATION";
        case GL_INVALID_FRAMEBUFFER_OPERATION:
            return "GL_INVALID_FRAMEBUFFER_OPERATION";
        case GL_OUT_OF_MEMORY:
            return "GL_OUT_OF_MEMORY";
        case GL_STACK_OVERFLOW:
            return "GL_STACK_OVERFLOW";
        case GL_STACK_UNDERFLOW:
            return "GL_STACK_UNDERFLOW";
        default:
            return "unknown GL error";
    }
}

std::string hex(unsigned v) {
    char buf[16];
    std::snprintf(buf, sizeof buf, "0x%04x", v);
    return buf;
}

/// glGetError after each stage, so a failure names the stage instead of a later symptom.
void check_gl(const char* stage) {
    GLenum e = glGetError();
    if (e == GL_NO_ERROR) return;
    while (glGetError() != GL_NO_ERROR) {
    }
    throw Error(std::string("OSMesa backend: ") + gl_error_name(e) + " (" + hex(e) + ") in " +
                stage);
}

void check_framebuffer(GLuint fbo, const char* what) {
    glBindFramebuffer(GL_FRAMEBUFFER, fbo);
    GLenum s = glCheckFramebufferStatus(GL_FRAMEBUFFER);
    if (s == GL_FRAMEBUFFER_COMPLETE) return;
    const char* name = s == GL_FRAMEBUFFER_INCOMPLETE_ATTACHMENT           ? "incomplete attachment"
                       : s == GL_FRAMEBUFFER_INCOMPLETE_MISSING_ATTACHMENT ? "missing attachment"
                       : s == GL_FRAMEBUFFER_INCOMPLETE_MULTISAMPLE ? "incomplete multisample"
                       : s == GL_FRAMEBUFFER_UNSUPPORTED ? "unsupported format combination"
                                                         : "incomplete";
    throw Error(std::string("OSMesa backend: ") + what + " framebuffer is not complete: " + name +
                " (status " + hex(s) + ")");
}

// ---------------------------------------------------------------------------------------------
// GL object ownership

/// Owns one GL name; move-only. The context must be current when it is destroyed.
class GlHandle {
  public:
    using Deleter = void (*)(GLuint);
    GlHandle() = default;
    GlHandle(GLuint id, Deleter del) : id_(id), del_(del) {}
    GlHandle(GlHandle&& o) noexcept : id_(std::exchange(o.id_, 0)), del_(o.del_) {}
    GlHandle& operator=(GlHandle&& o) noexcept {
        if (this != &o) {
            reset();
            id_ = std::exchange(o.id_, 0);
            del_ = o.del_;
        }
        return *this;
    }
    GlHandle(const GlHandle&) = delete;
    GlHandle& operator=(const GlHandle&) = delete;
    ~GlHandle() { reset(); }

    void reset() {
        if (id_ != 0) del_(id_);
        id_ = 0;
    }
    GLuint get() const { return id_; }

  private:
    GLuint id_ = 0;
    Deleter del_ = nullptr;
};

// libOSMesa 22.3 exports the GL entry points only up to 4.4: none of the 4.5 direct state
// access functions link, so objects are edited the bind-to-edit way.

GlHandle make_buffer(const void* data, std::size_t bytes) {
    GLuint id = 0;
    glGenBuffers(1, &id);
    GlHandle h(id, [](GLuint i) { glDeleteBuffers(1, &i); });
    // Filled through the copy target so no vertex array's element binding is disturbed.
    glBindBuffer(GL_COPY_WRITE_BUFFER, id);
    glBufferStorage(GL_COPY_WRITE_BUFFER, GLsizeiptr(std::max<std::size_t>(bytes, 1)), data, 0);
    glBindBuffer(GL_COPY_WRITE_BUFFER, 0);
    return h;
}
GlHandle make_vertex_array() {
    GLuint id = 0;
    glGenVertexArrays(1, &id);
    return {id, [](GLuint i) { glDeleteVertexArrays(1, &i); }};
}
GlHandle make_framebuffer() {
    GLuint id = 0;
    glGenFramebuffers(1, &id);
    return {id, [](GLuint i) { glDeleteFramebuffers(1, &i); }};
}
GlHandle make_renderbuffer(GLenum format, int samples, int w, int h) {
    GLuint id = 0;
    glGenRenderbuffers(1, &id);
    GlHandle r(id, [](GLuint i) { glDeleteRenderbuffers(1, &i); });
    glBindRenderbuffer(GL_RENDERBUFFER, id);
    if (samples > 1)
        glRenderbufferStorageMultisample(GL_RENDERBUFFER, samples, format, w, h);
    else
        glRenderbufferStorage(GL_RENDERBUFFER, format, w, h);
    glBindRenderbuffer(GL_RENDERBUFFER, 0);
    return r;
}
GlHandle make_texture() {
    GLuint id = 0;
    glGenTextures(1, &id);
    return {id, [](GLuint i) { glDeleteTextures(1, &i); }};
}

GlHandle compile_shader(GLenum type, const char* source, const char* name) {
    GlHandle s(glCreateShader(type), glDeleteShader);
    glShaderSource(s.get(), 1, &source, nullptr);
    glCompileShader(s.get());
    GLint ok = GL_FALSE;
    glGetShaderiv(s.get(), GL_COMPILE_STATUS, &ok);
    if (!ok) {
        GLint len = 0;
        glGetShaderiv(s.get(), GL_INFO_LOG_LENGTH, &len);
        std::string log(std::size_t(std::max(len, 1)), '\0');
        glGetShaderInfoLog(s.get(), len, nullptr, log.data());
        throw Error(std::string("OSMesa backend: compiling shader ") + name + " failed: " + log);
    }
    return s;
}

GlHandle link_program(const char* vs, const char* fs, const char* name) {
    GlHandle v = compile_shader(GL_VERTEX_SHADER, vs, name);
    GlHandle f = compile_shader(GL_FRAGMENT_SHADER, fs, name);
    GlHandle p(glCreateProgram(), glDeleteProgram);
    glAttachShader(p.get(), v.get());
    glAttachShader(p.get(), f.get());
    glLinkProgram(p.get());
    GLint ok = GL_FALSE;
    glGetProgramiv(p.get(), GL_LINK_STATUS, &ok);
    if (!ok) {
        GLint len = 0;
        glGetProgramiv(p.get(), GL_INFO_LOG_LENGTH, &len);
        std::string log(std::size_t(std::max(len, 1)), '\0');
        glGetProgramInfoLog(p.get(), len, nullptr, log.data());
        throw Error(std::string("OSMesa backend: linking program ") + name + " failed: " + log);
    }
    glDetachShader(p.get(), v.get());
    glDetachShader(p.get(), f.get());
    return p;
}

// ---------------------------------------------------------------------------------------------
// Shaders

const char* const kDepthVertex = R"(#version 450 core
layout(location = 0) in vec3 a_position;
uniform mat4 u_view_proj;
void main() { gl_Position = u_view_proj * vec4(a_position, 1.0); }
)";

const char* const kDepthFragment = R"(#version 450 core
void main() {}
)";

const char* const kLitVertex = R"(#version 450 core
layout(location = 0) in vec3 a_position;
layout(location = 1) in vec3 a_normal;
uniform mat4 u_view_proj;
out vec3 v_position;
out vec3 v_normal;
void main() {
    v_position = a_position;  // meshes are in world space
    v_normal = a_normal;
    gl_Position = u_view_proj * vec4(a_position, 1.0);
}
)";

// Compiled twice, with GROUND 0 (objects) and GROUND 1 (the ground plane): llvmpipe runs
// both sides of a branch under an execution mask, so the variant that is not drawing drops
// the checker, the fog and the highlight rather than paying for them on every fragment.
const char* const kLitFragment = R"(
in vec3 v_position;
in vec3 v_normal;
layout(location = 0) out vec4 o_color;

const int kMaxLights = 8;
uniform vec3 u_eye;
uniform vec3 u_albedo;
uniform float u_specular;
uniform float u_shininess;
uniform float u_opacity;
uniform float u_ambient;
uniform int u_light_count;
uniform vec3 u_light_position[kMaxLights];
uniform vec3 u_light_radiance[kMaxLights];  // colour * intensity

uniform bool u_shadows;
uniform sampler2DShadow u_shadow_map;
uniform mat4 u_light_view_proj;
uniform vec3 u_light_axis;          // unit view direction of the shadow frustum
uniform float u_shadow_texel_angle; // texel size in metres per metre of depth from the light
uniform float u_shadow_texel_uv;    // 1 / shadow map size

uniform float u_checker_cell;
uniform vec3 u_background;
uniform vec2 u_fog_range;  // horizontal distance from the eye where the ground fades out

// Shadow map coordinates (uv, reference depth) of p. The normal offset (Holbert 2011), in
// texel footprints along n, complements the slope-scaled polygon offset of the
// depth pass against acne.
vec3 shadow_coord(vec3 p, vec3 n, float offset_texels) {
    float depth = dot(p - u_light_position[0], u_light_axis);
    vec4 c = u_light_view_proj * vec4(p + n * (offset_texels * depth * u_shadow_texel_angle), 1.0);
    if (c.w <= 0.0) return vec3(0.5, 0.5, 2.0);  // behind the light: never shadowed
    vec3 s = c.xyz / c.w;
    return vec3(s.xy * 0.5 + 0.5, s.z);
}

// Percentage-closer filtering (Reeves, Salesin and Cook 1987): 3x3 taps of the hardware 2x2
// compare filter, `spacing` apart in uv.
float light_visibility(vec3 s, float spacing) {
    // Outside the frustum nothing casts: the frustum holds every caster and its shadow.
    if (any(lessThan(s.xy, vec2(0.0))) || any(greaterThan(s.xy, vec2(1.0))) || s.z >= 1.0)
        return 1.0;
    float sum = 0.0;
    for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx)
            sum += textureLod(u_shadow_map, vec3(s.xy + vec2(dx, dy) * spacing, s.z), 0.0);
    return sum / 9.0;
}

// Box-filtered checker (the analytic integral of a square wave over the pixel footprint), so
// distant cells average to grey instead of aliasing into moire.
float checker(vec2 p) {
    vec2 w = max(fwidth(p), vec2(1e-4));
    vec2 i = 2.0 * (abs(fract((p - 0.5 * w) * 0.5) - 0.5) -
                    abs(fract((p + 0.5 * w) * 0.5) - 0.5)) / w;
    return 0.5 - 0.5 * i.x * i.y;
}

// IEC 61966-2-1 sRGB transfer function; lighting above is in linear space.
vec3 srgb_encode(vec3 c) {
    return mix(12.92 * c, 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055, step(0.0031308, c));
}

void main() {
    vec3 n = v_normal * inversesqrt(max(dot(v_normal, v_normal), 1e-20));
    if (!gl_FrontFacing) n = -n;  // open surfaces are seen from both sides
    vec3 v = normalize(u_eye - v_position);
    vec3 albedo = u_albedo;
#if GROUND
    albedo *= 1.0 - 0.12 * checker(v_position.xz / u_checker_cell);
#endif

    // In uniform control flow, so that the derivatives exist: the kernel widens to half a
    // pixel's footprint in the map, which anti-aliases shadow edges (MSAA only smooths
    // geometry edges); capped so grazing views do not blur whole shadows away.
    vec3 sc = vec3(0.0);
    float spacing = u_shadow_texel_uv;
    if (u_shadows) {
        vec2 footprint = fwidth(shadow_coord(v_position, n, 1.5).xy);
        spacing = clamp(0.5 * max(footprint.x, footprint.y), u_shadow_texel_uv,
                        16.0 * u_shadow_texel_uv);
        // A wider kernel reaches further across a curved surface: offset by its radius too.
        sc = shadow_coord(v_position, n, 1.5 + 1.5 * spacing / u_shadow_texel_uv);
    }

    vec3 color = u_ambient * albedo;
    for (int i = 0; i < u_light_count; ++i) {
        vec3 l = normalize(u_light_position[i] - v_position);
        float ndl = dot(n, l);
        if (ndl <= 0.0) continue;
#if GROUND
        float spec = 0.0;  // a matte floor
#else
        vec3 h = normalize(l + v);
        float spec = u_specular * pow(max(dot(n, h), 0.0), u_shininess);
#endif
        float vis = (i == 0 && u_shadows) ? light_visibility(sc, spacing) : 1.0;
        color += vis * u_light_radiance[i] * (albedo * ndl + spec);
    }
#if GROUND
    float r = length((v_position - u_eye).xz);
    color = mix(color, u_background, smoothstep(u_fog_range.x, u_fog_range.y, r));
#endif
    o_color = vec4(srgb_encode(clamp(color, 0.0, 1.0)), u_opacity);
}
)";

struct LitProgram {
    GlHandle program;
    GLint view_proj, eye, albedo, specular, shininess, opacity, ambient, light_count,
        light_position, light_radiance, shadows, shadow_map, light_view_proj, light_axis,
        shadow_texel_angle, shadow_texel_uv, checker_cell, background, fog_range;
};

/// A uniform's location; a missing one throws unless `optional` (used by one variant only;
/// glUniform* ignores location -1).
GLint uniform(const GlHandle& program, const char* name, bool optional = false) {
    GLint loc = glGetUniformLocation(program.get(), name);
    if (loc < 0 && !optional)
        throw Error(std::string("OSMesa backend: shader has no uniform ") + name);
    return loc;
}

LitProgram make_lit_program(bool ground) {
    LitProgram p;
    const std::string fs =
        std::string("#version 450 core\n#define GROUND ") + (ground ? "1" : "0") + kLitFragment;
    p.program = link_program(kLitVertex, fs.c_str(), ground ? "lit (ground)" : "lit (objects)");
    const GlHandle& g = p.program;
    p.view_proj = uniform(g, "u_view_proj");
    p.eye = uniform(g, "u_eye");
    p.albedo = uniform(g, "u_albedo");
    p.specular = uniform(g, "u_specular", ground);
    p.shininess = uniform(g, "u_shininess", ground);
    p.opacity = uniform(g, "u_opacity");
    p.ambient = uniform(g, "u_ambient");
    p.light_count = uniform(g, "u_light_count");
    p.light_position = uniform(g, "u_light_position");
    p.light_radiance = uniform(g, "u_light_radiance");
    p.shadows = uniform(g, "u_shadows");
    p.shadow_map = uniform(g, "u_shadow_map");
    p.light_view_proj = uniform(g, "u_light_view_proj");
    p.light_axis = uniform(g, "u_light_axis");
    p.shadow_texel_angle = uniform(g, "u_shadow_texel_angle");
    p.shadow_texel_uv = uniform(g, "u_shadow_texel_uv");
    p.checker_cell = uniform(g, "u_checker_cell", !ground);
    p.background = uniform(g, "u_background", !ground);
    p.fog_range = uniform(g, "u_fog_range", !ground);
    return p;
}

// ---------------------------------------------------------------------------------------------
// Camera and light frusta

V3 to_f(const Vec3& v) { return v.cast<float>(); }

/// Right-handed view matrix looking along `fwd` (unit); `up` need not be orthogonal to it.
Mat4 view_matrix(const V3& eye, const V3& fwd, V3 up) {
    V3 right = fwd.cross(up);
    if (right.norm() < 1e-6f) {  // up parallel to the view direction: any other up will do
        up = std::abs(fwd.y()) < 0.9f ? V3(0, 1, 0) : V3(1, 0, 0);
        right = fwd.cross(up);
    }
    right.normalize();
    V3 u = right.cross(fwd);
    Mat4 m = Mat4::Identity();
    m.block<1, 3>(0, 0) = right.transpose();
    m.block<1, 3>(1, 0) = u.transpose();
    m.block<1, 3>(2, 0) = -fwd.transpose();
    m(0, 3) = -right.dot(eye);
    m(1, 3) = -u.dot(eye);
    m(2, 3) = fwd.dot(eye);
    return m;
}

/// Perspective projection for glClipControl(GL_ZERO_TO_ONE). `reversed` maps near to depth 1
/// and far to 0: with a float depth buffer this keeps precision nearly uniform in log depth,
/// so the near plane can sit close to the eye while the ground stretches far away.
/// @see Lapidous and Jiao, Optimal Depth Buffer for Low-Cost Graphics Hardware, HWWS 1999
Mat4 perspective(float tan_half_fov_y, float aspect, float n, float f, bool reversed) {
    Mat4 m = Mat4::Zero();
    m(0, 0) = 1.0f / (tan_half_fov_y * aspect);
    m(1, 1) = 1.0f / tan_half_fov_y;
    if (reversed) {
        m(2, 2) = n / (f - n);
        m(2, 3) = n * f / (f - n);
    } else {
        m(2, 2) = -f / (f - n);
        m(2, 3) = -f * n / (f - n);
    }
    m(3, 2) = -1.0f;
    return m;
}

std::array<V3, 8> corners(const Aabb& b) {
    std::array<V3, 8> c;
    for (int i = 0; i < 8; ++i)
        c[i] = V3(float(i & 1 ? b.max.x() : b.min.x()), float(i & 2 ? b.max.y() : b.min.y()),
                  float(i & 4 ? b.max.z() : b.min.z()));
    return c;
}

struct ShadowFrustum {
    Mat4 view_proj = Mat4::Identity();
    V3 axis = V3(0, 0, -1);
    float texel_angle = 0;  ///< texel size per metre of depth along the axis
};

/// Where the preview puts a light: a point light where it is, an area light at its centre,
/// the sun far away against its direction (50 camera distances from the look-at point).
V3 preview_light_position(const Light& l, const Camera& cam) {
    if (l.type != LightType::directional) return to_f(l.position);
    const Real far = 50 * std::max((cam.eye - cam.look_at).norm(), Real(1));
    return to_f(cam.look_at - l.direction.normalized() * far);
}

/// A perspective frustum from the point light that holds every caster and, when the ground
/// is drawn, the ground area those casters can shadow (box corners projected from the light
/// onto the plane), so the map's texels are spent only where shadows can appear.
ShadowFrustum fit_shadow_frustum(const V3& light, const Aabb& casters, bool ground,
                                 float ground_y) {
    std::vector<V3> pts;
    for (const V3& c : corners(casters)) {
        pts.push_back(c);
        if (ground && light.y() > c.y() + 1e-6f && light.y() > ground_y) {
            // Grazing light throws shadows towards infinity; beyond 50 box-to-light distances
            // they are lost in the ground's fog anyway.
            float t = std::min((light.y() - ground_y) / (light.y() - c.y()), 50.0f);
            pts.push_back(light + (c - light) * t);
        }
    }
    Eigen::AlignedBox3f box;
    for (const V3& p : pts) box.extend(p);
    V3 axis = box.center() - light;
    if (axis.norm() < 1e-6f) axis = V3(0, -1, 0);
    axis.normalize();

    float zmin = std::numeric_limits<float>::max(), zmax = 0, tan_half = 0;
    for (const V3& p : pts) {
        V3 d = p - light;
        float z = d.dot(axis);
        zmax = std::max(zmax, z);
        zmin = std::min(zmin, z);
        float lateral = (d - z * axis).norm();
        // A point at or behind the light plane needs the widest cone we allow.
        tan_half = z > 1e-6f ? std::max(tan_half, lateral / z) : std::tan(kMaxShadowHalfAngle);
    }
    tan_half = std::min(tan_half * 1.02f + 1e-4f, std::tan(kMaxShadowHalfAngle));
    float f = std::max(zmax * 1.05f, 1e-3f);
    float n = std::clamp(zmin * 0.95f, f * 1e-4f, f * 0.5f);

    ShadowFrustum s;
    s.axis = axis;
    s.view_proj = perspective(tan_half, 1.0f, n, f, false) * view_matrix(light, axis, V3(0, 1, 0));
    s.texel_angle = 2.0f * tan_half / float(kShadowMapSize);
    return s;
}

/// A "nice" length (1, 2 or 5 times a power of ten) at or below x.
float nice_floor(float x) {
    float p = std::pow(10.0f, std::floor(std::log10(x)));
    float m = x / p;
    return p * (m >= 5 ? 5.0f : m >= 2 ? 2.0f : 1.0f);
}

// ---------------------------------------------------------------------------------------------
// Meshes on the GPU

/// A GL buffer kept from frame to frame and refilled in place: reallocating tens of
/// megabytes per frame costs more in page faults than the copy itself.
class StreamBuffer {
  public:
    GLuint get() const { return buffer_.get(); }
    void fill(const void* data, std::size_t bytes) {
        if (buffer_.get() == 0) {
            GLuint id = 0;
            glGenBuffers(1, &id);
            buffer_ = GlHandle(id, [](GLuint i) { glDeleteBuffers(1, &i); });
        }
        // The copy target leaves every vertex array's element binding alone.
        glBindBuffer(GL_COPY_WRITE_BUFFER, buffer_.get());
        if (bytes > capacity_ || capacity_ == 0) {
            capacity_ = std::max<std::size_t>(bytes, 1);
            glBufferData(GL_COPY_WRITE_BUFFER, GLsizeiptr(capacity_), nullptr, GL_DYNAMIC_DRAW);
        }
        glBufferSubData(GL_COPY_WRITE_BUFFER, 0, GLsizeiptr(bytes), data);
        glBindBuffer(GL_COPY_WRITE_BUFFER, 0);
    }

  private:
    GlHandle buffer_;
    std::size_t capacity_ = 0;
};

/// GPU storage for the k-th object of the scene, reused by the next frame's k-th object.
struct MeshSlot {
    GlHandle vao;
    StreamBuffer positions, normals, indices;
    std::vector<Vec3f> flat_positions, flat_normals;  ///< scratch for meshes without normals
};

struct GpuMesh {
    const Object* object = nullptr;
    const MeshSlot* slot = nullptr;
    GLsizei count = 0;  ///< vertices to draw
    bool indexed = false;
    Aabb bounds;
};

/// Uploads positions and normals as-is (Vec3f is packed), or, without normals, one vertex
/// per triangle corner carrying the face normal (flat shading).
GpuMesh upload(const Object& object, MeshSlot& slot) {
    const TriangleMesh& m = *object.mesh;
    const std::size_t nv = m.positions.size(), nt = m.triangles.size();
    if (nt * 3 > std::size_t(std::numeric_limits<GLsizei>::max()))
        throw ConfigError("OSMesa backend: object '" + object.name + "' has " + std::to_string(nt) +
                          " triangles, more than one draw call takes");
    if (!m.normals.empty() && m.normals.size() != nv)
        throw Error("OSMesa backend: object '" + object.name + "' has " +
                    std::to_string(m.normals.size()) + " normals for " + std::to_string(nv) +
                    " positions");
    for (std::size_t t = 0; t < nt; ++t)
        for (int k = 0; k < 3; ++k)
            if (m.triangles[t][k] < 0 || std::size_t(m.triangles[t][k]) >= nv)
                throw Error("OSMesa backend: object '" + object.name + "': triangle " +
                            std::to_string(t) + " refers to vertex " +
                            std::to_string(m.triangles[t][k]) + " but the mesh has " +
                            std::to_string(nv));

    GpuMesh g;
    g.object = &object;
    g.slot = &slot;
    g.bounds = m.bounds();
    g.count = GLsizei(nt * 3);
    if (slot.vao.get() == 0) slot.vao = make_vertex_array();
    if (!m.normals.empty()) {
        g.indexed = true;
        slot.positions.fill(m.positions.data(), nv * sizeof(Vec3f));
        slot.normals.fill(m.normals.data(), nv * sizeof(Vec3f));
        slot.indices.fill(m.triangles.data(), nt * sizeof(Tri));
    } else {
        std::vector<Vec3f>&p = slot.flat_positions, &n = slot.flat_normals;
        p.resize(nt * 3);
        n.resize(nt * 3);
        parallel_for(0, nt, [&](std::size_t t) {
            const Tri& tri = m.triangles[t];
            Vec3f a = m.positions[tri[0]], b = m.positions[tri[1]], c = m.positions[tri[2]];
            Vec3f fn = (b - a).cross(c - a);
            float len = fn.norm();
            fn = len > 0 ? Vec3f(fn / len) : Vec3f::Zero();  // degenerate: ambient only
            p[3 * t] = a, p[3 * t + 1] = b, p[3 * t + 2] = c;
            n[3 * t] = n[3 * t + 1] = n[3 * t + 2] = fn;
        });
        slot.positions.fill(p.data(), p.size() * sizeof(Vec3f));
        slot.normals.fill(n.data(), n.size() * sizeof(Vec3f));
    }
    glBindVertexArray(slot.vao.get());
    const GLuint buffers[2] = {slot.positions.get(), slot.normals.get()};
    for (GLuint a = 0; a < 2; ++a) {
        glBindBuffer(GL_ARRAY_BUFFER, buffers[a]);
        glVertexAttribPointer(a, 3, GL_FLOAT, GL_FALSE, sizeof(Vec3f), nullptr);
        glEnableVertexAttribArray(a);
    }
    // Element binding is VAO state; a slot that switched to flat shading unbinds it.
    glBindBuffer(GL_ELEMENT_ARRAY_BUFFER, g.indexed ? slot.indices.get() : 0);
    glBindVertexArray(0);
    glBindBuffer(GL_ARRAY_BUFFER, 0);
    return g;
}

void draw(const GpuMesh& g) {
    glBindVertexArray(g.slot->vao.get());
    if (g.indexed)
        glDrawElements(GL_TRIANGLES, g.count, GL_UNSIGNED_INT, nullptr);
    else
        glDrawArrays(GL_TRIANGLES, 0, g.count);
}

float srgb_encode(float c) {
    c = std::clamp(c, 0.0f, 1.0f);
    return c <= 0.0031308f ? 12.92f * c : 1.055f * std::pow(c, 1.0f / 2.4f) - 0.055f;
}

void validate(const RenderScene& scene, const RenderSettings& settings) {
    auto fail = [](const std::string& m) { throw ConfigError("OSMesa backend: " + m); };
    if (settings.width < 1 || settings.height < 1)
        fail("image size must be at least 1x1, got " + std::to_string(settings.width) + "x" +
             std::to_string(settings.height));
    if (settings.samples < 1)
        fail("samples must be >= 1 (1 = no anti-aliasing), got " +
             std::to_string(settings.samples));
    if (settings.threads < 0)
        fail("threads must be >= 0 (0 = default), got " + std::to_string(settings.threads));
    const Camera& c = scene.camera;
    if (!c.eye.allFinite() || !c.look_at.allFinite() || !c.up.allFinite())
        fail("camera eye, look_at and up must be finite");
    if (!((c.look_at - c.eye).norm() > 0)) fail("camera eye and look_at coincide");
    if (!(c.fov_deg > 0 && c.fov_deg < 180))
        fail("camera fov_deg must be in (0, 180), got " + std::to_string(c.fov_deg));
    if (scene.lights.size() > std::size_t(kMaxLights))
        fail("at most " + std::to_string(kMaxLights) + " lights, got " +
             std::to_string(scene.lights.size()));
    for (const Object& o : scene.objects)
        if (o.mesh == nullptr) fail("object '" + o.name + "' has no mesh");
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Context

namespace {

/// GL objects that live as long as the context; destroyed while it is current.
struct GlState {
    LitProgram lit_objects, lit_ground;
    GlHandle depth_program;
    GLint depth_view_proj = -1;
    GlHandle shadow_map, shadow_fbo;
    // Render targets, rebuilt when the size or sample count changes.
    int width = 0, height = 0, samples = 0;
    GlHandle ms_fbo, ms_color, ms_depth;          // multisampled, drawn into (samples > 1)
    GlHandle resolve_fbo, resolve_color, depth1;  // single-sample; depth1 only if samples == 1
    // One per object of the last frame (unique_ptr: GpuMesh points into them).
    std::vector<std::unique_ptr<MeshSlot>> slots;
};

}  // namespace

struct OsmesaRenderContext {
    OSMesaContext ctx = nullptr;
    // OSMesaMakeCurrent wants a colour buffer; every pass draws into our own FBOs instead.
    std::array<std::uint8_t, 4> dummy{};
    int max_samples = 1, max_size = 0;
    std::unique_ptr<GlState> gl;

    void make_current() {
        if (!OSMesaMakeCurrent(ctx, dummy.data(), GL_UNSIGNED_BYTE, 1, 1))
            throw Error("OSMesa backend: OSMesaMakeCurrent failed");
    }
    static void release() { OSMesaMakeCurrent(nullptr, nullptr, 0, 0, 0); }

    ~OsmesaRenderContext() {
        if (ctx == nullptr) return;
        if (OSMesaMakeCurrent(ctx, dummy.data(), GL_UNSIGNED_BYTE, 1, 1)) gl.reset();
        release();
        OSMesaDestroyContext(ctx);
    }
};

namespace {

/// Makes the context current for one render() and releases it on every exit path.
struct CurrentScope {
    explicit CurrentScope(OsmesaRenderContext& c) { c.make_current(); }
    ~CurrentScope() { OsmesaRenderContext::release(); }
};

}  // namespace

OsmesaBackend::OsmesaBackend() = default;
OsmesaBackend::~OsmesaBackend() = default;

namespace {

void create_context(OsmesaRenderContext& c, int threads) {
    // llvmpipe reads LP_NUM_THREADS when the process's first context creates its screen.
    if (threads > 0) setenv("LP_NUM_THREADS", std::to_string(threads).c_str(), /*overwrite=*/0);
    const int attribs[] = {OSMESA_FORMAT,
                           OSMESA_RGBA,
                           OSMESA_DEPTH_BITS,
                           0,
                           OSMESA_STENCIL_BITS,
                           0,
                           OSMESA_PROFILE,
                           OSMESA_CORE_PROFILE,
                           OSMESA_CONTEXT_MAJOR_VERSION,
                           4,
                           OSMESA_CONTEXT_MINOR_VERSION,
                           5,
                           0};
    c.ctx = OSMesaCreateContextAttribs(attribs, nullptr);
    if (c.ctx == nullptr)
        throw Error(
            "OSMesa backend: OSMesaCreateContextAttribs failed to create an OpenGL 4.5 core "
            "context (is libOSMesa the Gallium llvmpipe build of Mesa >= 20?)");
    c.make_current();
    glGetIntegerv(GL_MAX_SAMPLES, &c.max_samples);
    glGetIntegerv(GL_MAX_RENDERBUFFER_SIZE, &c.max_size);

    auto gl = std::make_unique<GlState>();
    gl->lit_objects = make_lit_program(false);
    gl->lit_ground = make_lit_program(true);
    gl->depth_program = link_program(kDepthVertex, kDepthFragment, "depth");
    gl->depth_view_proj = uniform(gl->depth_program, "u_view_proj");

    // Shadow map: a float depth texture sampled with hardware depth comparison, so one
    // bilinear fetch is already a 2x2 PCF.
    gl->shadow_map = make_texture();
    glBindTexture(GL_TEXTURE_2D, gl->shadow_map.get());
    glTexStorage2D(GL_TEXTURE_2D, 1, GL_DEPTH_COMPONENT32F, kShadowMapSize, kShadowMapSize);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_LINEAR);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_COMPARE_MODE, GL_COMPARE_REF_TO_TEXTURE);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_COMPARE_FUNC, GL_LEQUAL);
    glBindTexture(GL_TEXTURE_2D, 0);
    gl->shadow_fbo = make_framebuffer();
    glBindFramebuffer(GL_FRAMEBUFFER, gl->shadow_fbo.get());
    glFramebufferTexture2D(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_TEXTURE_2D, gl->shadow_map.get(),
                           0);
    glDrawBuffer(GL_NONE);
    glReadBuffer(GL_NONE);
    check_framebuffer(gl->shadow_fbo.get(), "shadow map");

    // Depth in [0, 1] for both passes: the main pass uses reversed Z, see perspective().
    // glClipControl (GL 4.5) is not among libOSMesa's exported symbols; the driver has it.
    auto clip_control =
        reinterpret_cast<PFNGLCLIPCONTROLPROC>(OSMesaGetProcAddress("glClipControl"));
    if (clip_control == nullptr)
        throw Error("OSMesa backend: the GL driver has no glClipControl (GL 4.5 is required)");
    clip_control(GL_LOWER_LEFT, GL_ZERO_TO_ONE);
    glBindFramebuffer(GL_FRAMEBUFFER, 0);
    check_gl("context set-up");
    c.gl = std::move(gl);
}

void ensure_targets(GlState& gl, int w, int h, int samples) {
    if (gl.width == w && gl.height == h && gl.samples == samples) return;
    gl.ms_fbo.reset(), gl.ms_color.reset(), gl.ms_depth.reset();
    gl.resolve_fbo.reset(), gl.resolve_color.reset(), gl.depth1.reset();
    gl.width = gl.height = gl.samples = 0;

    gl.resolve_fbo = make_framebuffer();
    gl.resolve_color = make_renderbuffer(GL_RGBA8, 1, w, h);
    glBindFramebuffer(GL_FRAMEBUFFER, gl.resolve_fbo.get());
    glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_RENDERBUFFER,
                              gl.resolve_color.get());
    if (samples > 1) {
        gl.ms_fbo = make_framebuffer();
        gl.ms_color = make_renderbuffer(GL_RGBA8, samples, w, h);
        gl.ms_depth = make_renderbuffer(GL_DEPTH_COMPONENT32F, samples, w, h);
        glBindFramebuffer(GL_FRAMEBUFFER, gl.ms_fbo.get());
        glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_RENDERBUFFER,
                                  gl.ms_color.get());
        glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER,
                                  gl.ms_depth.get());
        check_gl("creating the multisampled render target");
        check_framebuffer(gl.ms_fbo.get(), "multisampled colour+depth");
    } else {
        gl.depth1 = make_renderbuffer(GL_DEPTH_COMPONENT32F, 1, w, h);
        glBindFramebuffer(GL_FRAMEBUFFER, gl.resolve_fbo.get());
        glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER,
                                  gl.depth1.get());
    }
    check_gl("creating the render target");
    check_framebuffer(gl.resolve_fbo.get(), "resolve");
    gl.width = w, gl.height = h, gl.samples = samples;
}

}  // namespace

/// Spheres as meshes for the rasteriser: one icosphere of 80 triangles per particle, merged
/// per set (a debug view; the path tracer intersects true spheres). Implicit liquids are
/// previewed the same way, each particle a sphere of the layer's thickness (Kim 2000 §6).
std::vector<SphereSet> preview_spheres(const RenderScene& scene) {
    std::vector<SphereSet> sets = scene.spheres;
    for (const ImplicitObject& imp : scene.implicits) {
        const float r = imp.field ? float(imp.field->profile().thickness) : 0.0f;
        sets.push_back(
            {imp.name, imp.particles, std::vector<float>(imp.particles.size(), r), imp.material});
    }
    return sets;
}

std::vector<TriangleMesh> sphere_meshes(const std::vector<SphereSet>& sets) {
    const TriangleMesh unit = icosphere_mesh(Vec3f::Zero(), 1.0f, 1);
    std::vector<TriangleMesh> meshes;
    for (const SphereSet& set : sets) {
        TriangleMesh m;
        m.positions.reserve(set.centers.size() * unit.positions.size());
        m.normals.reserve(m.positions.capacity());
        m.triangles.reserve(set.centers.size() * unit.triangles.size());
        for (std::size_t i = 0; i < set.centers.size(); ++i) {
            const int base = int(m.positions.size());
            for (std::size_t v = 0; v < unit.positions.size(); ++v) {
                m.positions.push_back(set.centers[i] + unit.positions[v] * set.radii[i]);
                m.normals.push_back(unit.normals[v]);
            }
            for (const Tri& t : unit.triangles)
                m.triangles.emplace_back(t[0] + base, t[1] + base, t[2] + base);
        }
        meshes.push_back(std::move(m));
    }
    return meshes;
}

Image OsmesaBackend::render(const RenderScene& input, const RenderSettings& settings) {
    std::vector<TriangleMesh> sphere_mesh_storage;
    RenderScene with_spheres;
    const bool spheres = !input.spheres.empty() || !input.implicits.empty();
    if (spheres) {
        const std::vector<SphereSet> sets = preview_spheres(input);
        sphere_mesh_storage = sphere_meshes(sets);
        with_spheres = input;
        with_spheres.spheres.clear();
        with_spheres.implicits.clear();
        for (std::size_t i = 0; i < sets.size(); ++i)
            with_spheres.objects.push_back(
                {sets[i].name, &sphere_mesh_storage[i], sets[i].material, true});
    }
    const RenderScene& scene = spheres ? with_spheres : input;
    validate(scene, settings);
    if (!context_) {
        auto c = std::make_unique<OsmesaRenderContext>();
        create_context(*c, settings.threads);
        OsmesaRenderContext::release();
        context_ = std::move(c);
    }
    OsmesaRenderContext& c = *context_;
    CurrentScope current(c);
    while (glGetError() != GL_NO_ERROR) {
    }
    GlState& gl = *c.gl;

    const int w = settings.width, h = settings.height;
    if (w > c.max_size || h > c.max_size)
        throw ConfigError("OSMesa backend: image " + std::to_string(w) + "x" + std::to_string(h) +
                          " exceeds GL_MAX_RENDERBUFFER_SIZE " + std::to_string(c.max_size));
    const int samples = std::clamp(settings.samples, 1, std::max(c.max_samples, 1));
    ensure_targets(gl, w, h, samples);

    // 1. Geometry.
    std::vector<GpuMesh> meshes;
    meshes.reserve(scene.objects.size());
    Aabb bounds;
    for (const Object& o : scene.objects) {
        if (o.mesh->empty()) continue;
        if (gl.slots.size() == meshes.size()) gl.slots.push_back(std::make_unique<MeshSlot>());
        meshes.push_back(upload(o, *gl.slots[meshes.size()]));
        bounds.extend(meshes.back().bounds);
    }
    gl.slots.resize(meshes.size());  // frees the storage of objects that went away
    check_gl("uploading meshes");

    const Camera& cam = scene.camera;
    const V3 eye = to_f(cam.eye), target = to_f(cam.look_at);
    const V3 fwd = (target - eye).normalized();
    const float dist = (target - eye).norm();
    const float ground_y = float(scene.ground_height);
    const float aspect = float(w) / float(h);
    const float tan_half = std::tan(float(cam.fov_deg) * float(M_PI) / 360.0f);

    // The ground: a square centred under the eye, far larger than the view of the scene; it
    // fades into the background before its edge (fog_end < half size), so it reads as
    // infinite. Its scale follows the camera distance, not the scene bounds, so a checker
    // cell keeps its size from frame to frame while the liquid moves.
    const float ground_half =
        32.0f * std::max(dist, bounds.empty() ? 0.0f : float(bounds.size().norm()));
    const std::array<float, 2> fog = {8.0f * dist, 0.9f * ground_half};
    const float checker_cell = nice_floor(dist / 20.0f);
    const V3 gc(eye.x(), ground_y, eye.z());
    const std::array<V3, 4> ground_quad = {
        gc + V3(-ground_half, 0, -ground_half), gc + V3(-ground_half, 0, ground_half),
        gc + V3(ground_half, 0, -ground_half), gc + V3(ground_half, 0, ground_half)};

    // Near and far planes from what can be visible: the objects' box and the ground.
    float zmin = std::numeric_limits<float>::max(), zmax = 0;
    if (!bounds.empty())
        for (const V3& p : corners(bounds)) {
            zmin = std::min(zmin, (p - eye).dot(fwd));
            zmax = std::max(zmax, (p - eye).dot(fwd));
        }
    if (scene.ground) {
        for (const V3& p : ground_quad) zmax = std::max(zmax, (p - eye).dot(fwd));
        // No ground point is nearer than the eye's height; in view depth, at least that times
        // the cosine of the frustum's half-diagonal.
        float tan_diag = tan_half * std::sqrt(1.0f + aspect * aspect);
        zmin = std::min(zmin, std::abs(eye.y() - ground_y) / std::sqrt(1.0f + tan_diag * tan_diag));
    }
    if (zmax <= 0) zmax = std::max(dist, 1.0f);  // nothing in front of the camera
    const float far = zmax * 1.02f;
    const float near = std::clamp(zmin * 0.98f, far * 1e-6f, far * 0.5f);
    const Mat4 view_proj =
        perspective(tan_half, aspect, near, far, true) * view_matrix(eye, fwd, to_f(cam.up));

    // 2. Shadow pass from lights[0] (Williams 1978): only objects cast; the ground receives.
    const bool shadows = !scene.lights.empty() && !meshes.empty();
    ShadowFrustum sf;
    glBindFramebuffer(GL_FRAMEBUFFER, gl.shadow_fbo.get());
    glViewport(0, 0, kShadowMapSize, kShadowMapSize);
    glDisable(GL_BLEND);
    glDisable(GL_CULL_FACE);
    glEnable(GL_DEPTH_TEST);
    glDepthMask(GL_TRUE);
    glDepthFunc(GL_LESS);
    glClearDepth(1.0);
    glClear(GL_DEPTH_BUFFER_BIT);
    if (shadows) {
        sf = fit_shadow_frustum(preview_light_position(scene.lights[0], scene.camera), bounds,
                                scene.ground, ground_y);
        glUseProgram(gl.depth_program.get());
        glUniformMatrix4fv(gl.depth_view_proj, 1, GL_FALSE, sf.view_proj.data());
        // Slope-scaled depth bias against acne on surfaces lit at grazing angles; casters
        // in front of the near plane are clamped onto it, which still shadows correctly.
        glEnable(GL_POLYGON_OFFSET_FILL);
        glPolygonOffset(1.5f, 2.0f);
        glEnable(GL_DEPTH_CLAMP);
        // A closed mesh stores its back faces (second-depth shadow maps, Wang and Molnar
        // 1994): lit faces then lie well in front of the stored depth, which removes
        // self-shadowing acne outright and halves the pass.
        glCullFace(GL_FRONT);
        for (const GpuMesh& g : meshes) {
            // Mostly transparent objects (a glass tank) let the light through: in a preview
            // without refraction, an opaque shadow of them would darken all they hold.
            if (g.object->material.opacity < 0.5) continue;
            if (g.object->closed)
                glEnable(GL_CULL_FACE);
            else
                glDisable(GL_CULL_FACE);
            draw(g);
        }
        glDisable(GL_CULL_FACE);
        glDisable(GL_POLYGON_OFFSET_FILL);
        glDisable(GL_DEPTH_CLAMP);
    }
    check_gl("the shadow pass");

    // 3. Main pass.
    const GLuint target_fbo = samples > 1 ? gl.ms_fbo.get() : gl.resolve_fbo.get();
    glBindFramebuffer(GL_FRAMEBUFFER, target_fbo);
    glViewport(0, 0, w, h);
    const V3 bg = to_f(scene.background);
    glClearColor(srgb_encode(bg.x()), srgb_encode(bg.y()), srgb_encode(bg.z()), 1.0f);
    glClearDepth(0.0);  // reversed Z
    glDepthFunc(GL_GREATER);
    glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);

    std::vector<float> lpos, lrad;
    for (const Light& l : scene.lights) {
        // The path tracer's lights have physical units; the preview keeps their colour and
        // place (a point light's intensity stays a relative weight, as before).
        V3 p = preview_light_position(l, scene.camera);
        V3 r = to_f(l.type == LightType::point ? Vec3(l.color * l.intensity) : l.color);
        lpos.insert(lpos.end(), p.data(), p.data() + 3);
        lrad.insert(lrad.end(), r.data(), r.data() + 3);
    }
    glActiveTexture(GL_TEXTURE0);
    glBindTexture(GL_TEXTURE_2D, gl.shadow_map.get());
    for (const LitProgram* program : {&gl.lit_objects, &gl.lit_ground}) {
        const LitProgram& lp = *program;
        glUseProgram(lp.program.get());
        glUniformMatrix4fv(lp.view_proj, 1, GL_FALSE, view_proj.data());
        glUniform3fv(lp.eye, 1, eye.data());
        glUniform1f(lp.ambient, float(scene.ambient));
        glUniform1i(lp.light_count, GLint(scene.lights.size()));
        if (!scene.lights.empty()) {
            glUniform3fv(lp.light_position, GLsizei(scene.lights.size()), lpos.data());
            glUniform3fv(lp.light_radiance, GLsizei(scene.lights.size()), lrad.data());
        }
        glUniform1i(lp.shadows, shadows ? 1 : 0);
        glUniform1i(lp.shadow_map, 0);
        glUniformMatrix4fv(lp.light_view_proj, 1, GL_FALSE, sf.view_proj.data());
        glUniform3fv(lp.light_axis, 1, sf.axis.data());
        glUniform1f(lp.shadow_texel_angle, sf.texel_angle);
        glUniform1f(lp.shadow_texel_uv, 1.0f / float(kShadowMapSize));
        glUniform1f(lp.checker_cell, checker_cell);
        glUniform3fv(lp.background, 1, bg.data());
        glUniform2f(lp.fog_range, fog[0], fog[1]);
    }

    auto set_material = [&](const Material& m, bool ground) {
        const LitProgram& lp = ground ? gl.lit_ground : gl.lit_objects;
        glUseProgram(lp.program.get());
        V3 albedo = to_f(m.color);
        glUniform3fv(lp.albedo, 1, albedo.data());
        glUniform1f(lp.specular, float(m.specular));
        glUniform1f(lp.shininess, std::max(float(m.shininess), 1.0f));
        glUniform1f(lp.opacity, std::clamp(float(m.opacity), 0.0f, 1.0f));
    };

    // Opaque objects first, then the ground (it is hidden behind them most of the time).
    // Back faces of closed meshes are culled: with tiny triangles llvmpipe's cost is per
    // triangle, and multisampling makes each one several times dearer.
    std::vector<const GpuMesh*> transparent;
    glCullFace(GL_BACK);
    for (const GpuMesh& g : meshes) {
        if (g.object->material.opacity < 1) {
            transparent.push_back(&g);
            continue;
        }
        if (g.object->closed)
            glEnable(GL_CULL_FACE);
        else
            glDisable(GL_CULL_FACE);
        set_material(g.object->material, false);
        draw(g);
    }
    glDisable(GL_CULL_FACE);
    GlHandle ground_vao, ground_vbo;
    if (scene.ground) {
        std::vector<float> verts;  // position, normal
        for (const V3& p : ground_quad) verts.insert(verts.end(), {p.x(), p.y(), p.z(), 0, 1, 0});
        ground_vbo = make_buffer(verts.data(), verts.size() * sizeof(float));
        ground_vao = make_vertex_array();
        glBindVertexArray(ground_vao.get());
        glBindBuffer(GL_ARRAY_BUFFER, ground_vbo.get());
        for (GLuint a = 0; a < 2; ++a) {
            glVertexAttribPointer(a, 3, GL_FLOAT, GL_FALSE, 6 * sizeof(float),
                                  reinterpret_cast<const void*>(3 * a * sizeof(float)));
            glEnableVertexAttribArray(a);
        }
        glBindBuffer(GL_ARRAY_BUFFER, 0);
        Material ground;
        ground.color = scene.ground_color;
        ground.specular = 0;
        set_material(ground, true);
        glDrawArrays(GL_TRIANGLE_STRIP, 0, 4);
    }
    check_gl("drawing opaque geometry");

    // Transparent objects back to front, without depth writes, each as back faces then
    // front faces: correct for one convex layer, a fair preview otherwise.
    if (!transparent.empty()) {
        std::sort(transparent.begin(), transparent.end(), [&](const GpuMesh* a, const GpuMesh* b) {
            return (to_f(a->bounds.center()) - eye).squaredNorm() >
                   (to_f(b->bounds.center()) - eye).squaredNorm();
        });
        glEnable(GL_BLEND);
        // Alpha stays 1: the image is an opaque picture, not a layer for compositing.
        glBlendFuncSeparate(GL_SRC_ALPHA, GL_ONE_MINUS_SRC_ALPHA, GL_ZERO, GL_ONE);
        glDepthMask(GL_FALSE);
        glEnable(GL_CULL_FACE);
        for (const GpuMesh* g : transparent) {
            set_material(g->object->material, false);
            for (GLenum cull : {GL_FRONT, GL_BACK}) {
                glCullFace(cull);
                draw(*g);
            }
        }
        glDisable(GL_CULL_FACE);
        glDepthMask(GL_TRUE);
        glDisable(GL_BLEND);
        check_gl("drawing transparent objects");
    }
    glBindVertexArray(0);

    // 4. Resolve the samples, read back, flip to top-to-bottom rows.
    if (samples > 1) {
        glBindFramebuffer(GL_READ_FRAMEBUFFER, gl.ms_fbo.get());
        glBindFramebuffer(GL_DRAW_FRAMEBUFFER, gl.resolve_fbo.get());
        glBlitFramebuffer(0, 0, w, h, 0, 0, w, h, GL_COLOR_BUFFER_BIT, GL_NEAREST);
        check_gl("resolving the multisampled image");
    }
    Image img;
    img.width = w;
    img.height = h;
    img.rgba.resize(std::size_t(w) * h * 4);
    glBindFramebuffer(GL_READ_FRAMEBUFFER, gl.resolve_fbo.get());
    glReadBuffer(GL_COLOR_ATTACHMENT0);
    glPixelStorei(GL_PACK_ALIGNMENT, 1);
    glReadPixels(0, 0, w, h, GL_RGBA, GL_UNSIGNED_BYTE, img.rgba.data());
    check_gl("reading pixels");
    const std::size_t row = std::size_t(w) * 4;
    for (int y = 0; y < h / 2; ++y)
        std::swap_ranges(img.rgba.begin() + std::ptrdiff_t(y * row),
                         img.rgba.begin() + std::ptrdiff_t((y + 1) * row),
                         img.rgba.begin() + std::ptrdiff_t((h - 1 - y) * row));
    glBindFramebuffer(GL_FRAMEBUFFER, 0);
    return img;
}

}  // namespace tide::render
