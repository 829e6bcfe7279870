#include "core/mesh_animation.h"

#include <assimp/postprocess.h>
#include <assimp/scene.h>

#include <algorithm>
#include <assimp/Importer.hpp>
#include <map>

#include "core/error.h"

namespace tide {

namespace {

using V3 = Eigen::Vector3d;

Eigen::Affine3d to_eigen(const aiMatrix4x4& m) {
    Eigen::Matrix4d e;
    e << m.a1, m.a2, m.a3, m.a4, m.b1, m.b2, m.b3, m.b4, m.c1, m.c2, m.c3, m.c4, m.d1, m.d2, m.d3,
        m.d4;
    return Eigen::Affine3d(e);
}

V3 to_eigen(const aiVector3D& v) { return {v.x, v.y, v.z}; }

/// The value of piecewise-interpolated keys at t, held at the ends.
template <class T, class Mix>
T interpolate(const std::vector<T>& keys, double t, Mix mix) {
    if (t <= keys.front().time) return keys.front();
    if (t >= keys.back().time) return keys.back();
    const auto b = std::upper_bound(keys.begin(), keys.end(), t,
                                    [](double x, const T& k) { return x < k.time; });
    const auto a = b - 1;
    return {t, mix(a->value, b->value, (t - a->time) / (b->time - a->time))};
}

}  // namespace

MeshAnimation::MeshAnimation(const std::filesystem::path& file) {
    const std::string label = file.string();
    std::error_code ec;
    if (!std::filesystem::is_regular_file(file, ec))
        throw IoError("cannot open '" + label + "' (no such file)");
    Assimp::Importer importer;
    const aiScene* scene = importer.ReadFile(label, aiProcess_Triangulate);
    if (!scene || (scene->mFlags & AI_SCENE_FLAGS_INCOMPLETE) || !scene->mRootNode)
        throw IoError("cannot read '" + label + "': " + importer.GetErrorString());

    // Nodes depth first, so a parent always comes before its children.
    std::map<std::string, int> node_of;
    std::vector<std::pair<const aiNode*, int>> stack{{scene->mRootNode, -1}};
    std::vector<const aiNode*> source;
    while (!stack.empty()) {
        auto [n, parent] = stack.back();
        stack.pop_back();
        const int index = int(nodes_.size());
        nodes_.push_back({n->mName.C_Str(), parent, to_eigen(n->mTransformation)});
        source.push_back(n);
        node_of.try_emplace(n->mName.C_Str(), index);
        for (unsigned c = n->mNumChildren; c-- > 0;) stack.push_back({n->mChildren[c], index});
    }

    for (std::size_t n = 0; n < source.size(); ++n)
        for (unsigned k = 0; k < source[n]->mNumMeshes; ++k) {
            const aiMesh* mesh = scene->mMeshes[source[n]->mMeshes[k]];
            Instance in;
            in.node = int(n);
            in.mesh_name = mesh->mName.C_Str();
            in.first_vertex = vertex_count_;
            for (unsigned v = 0; v < mesh->mNumVertices; ++v)
                in.vertices.push_back(to_eigen(mesh->mVertices[v]));
            for (unsigned a = 0; a < mesh->mNumAnimMeshes; ++a) {
                const aiAnimMesh* am = mesh->mAnimMeshes[a];
                std::vector<V3> target = in.vertices;
                if (am->mVertices && am->mNumVertices == mesh->mNumVertices)
                    for (unsigned v = 0; v < mesh->mNumVertices; ++v)
                        target[v] = to_eigen(am->mVertices[v]);
                in.morph_targets.push_back(std::move(target));
            }
            if (mesh->mNumBones > 0) {
                in.influences.resize(mesh->mNumVertices);
                for (unsigned b = 0; b < mesh->mNumBones; ++b) {
                    const aiBone* bone = mesh->mBones[b];
                    const auto it = node_of.find(bone->mName.C_Str());
                    if (it == node_of.end())
                        throw IoError("'" + label + "': bone '" + bone->mName.C_Str() +
                                      "' of mesh '" + in.mesh_name + "' names no node");
                    in.bones.push_back({it->second, to_eigen(bone->mOffsetMatrix)});
                    for (unsigned w = 0; w < bone->mNumWeights; ++w) {
                        const aiVertexWeight& vw = bone->mWeights[w];
                        if (vw.mVertexId < mesh->mNumVertices && vw.mWeight > 0)
                            in.influences[vw.mVertexId].push_back({int(b), double(vw.mWeight)});
                    }
                }
                for (auto& list : in.influences) {  // the weights of a vertex sum to one
                    double sum = 0;
                    for (const Influence& i : list) sum += i.weight;
                    for (Influence& i : list) i.weight /= sum;
                }
            }
            for (unsigned f = 0; f < mesh->mNumFaces; ++f) {
                const aiFace& face = mesh->mFaces[f];
                if (face.mNumIndices != 3) continue;  // points and lines enclose nothing
                const auto base = std::int32_t(in.first_vertex);
                triangles_.emplace_back(base + std::int32_t(face.mIndices[0]),
                                        base + std::int32_t(face.mIndices[1]),
                                        base + std::int32_t(face.mIndices[2]));
            }
            vertex_count_ += in.vertices.size();
            instances_.push_back(std::move(in));
        }
    if (triangles_.empty()) throw IoError("'" + label + "': no triangles");

    for (unsigned a = 0; a < scene->mNumAnimations; ++a) {
        const aiAnimation* anim = scene->mAnimations[a];
        const double tps = anim->mTicksPerSecond > 0 ? anim->mTicksPerSecond : 25.0;
        Clip clip;
        for (unsigned c = 0; c < anim->mNumChannels; ++c) {
            const aiNodeAnim* ch = anim->mChannels[c];
            const auto it = node_of.find(ch->mNodeName.C_Str());
            if (it == node_of.end()) continue;  // animates nothing that holds a mesh or bone
            Channel out;
            out.node = it->second;
            for (unsigned k = 0; k < ch->mNumPositionKeys; ++k)
                out.translation.push_back(
                    {ch->mPositionKeys[k].mTime / tps, to_eigen(ch->mPositionKeys[k].mValue)});
            for (unsigned k = 0; k < ch->mNumScalingKeys; ++k)
                out.scale.push_back(
                    {ch->mScalingKeys[k].mTime / tps, to_eigen(ch->mScalingKeys[k].mValue)});
            for (unsigned k = 0; k < ch->mNumRotationKeys; ++k) {
                const aiQuaternion& q = ch->mRotationKeys[k].mValue;
                out.rotation.push_back({ch->mRotationKeys[k].mTime / tps,
                                        Eigen::Quaterniond(q.w, q.x, q.y, q.z).normalized()});
            }
            for (const auto* keys : {&out.translation, &out.scale})
                if (!keys->empty()) clip.duration = std::max(clip.duration, keys->back().time);
            if (!out.rotation.empty())
                clip.duration = std::max(clip.duration, out.rotation.back().time);
            clip.channels.push_back(std::move(out));
        }
        for (unsigned c = 0; c < anim->mNumMorphMeshChannels; ++c) {
            const aiMeshMorphAnim* ch = anim->mMorphMeshChannels[c];
            MorphChannel out;
            out.mesh_name = ch->mName.C_Str();
            for (unsigned k = 0; k < ch->mNumKeys; ++k) {
                const aiMeshMorphKey& key = ch->mKeys[k];
                std::vector<double> weights;
                for (unsigned i = 0; i < key.mNumValuesAndWeights; ++i) {
                    if (key.mValues[i] >= weights.size()) weights.resize(key.mValues[i] + 1, 0);
                    weights[key.mValues[i]] = key.mWeights[i];
                }
                out.weights.push_back({key.mTime / tps, std::move(weights)});
            }
            if (!out.weights.empty()) {
                clip.duration = std::max(clip.duration, out.weights.back().time);
                clip.morphs.push_back(std::move(out));
            }
        }
        clips_.push_back(std::move(clip));
        const std::string name = anim->mName.C_Str();
        clip_names_.push_back(name.empty() ? "clip_" + std::to_string(a) : name);
    }
    if (clips_.empty()) throw IoError("'" + label + "' has no animation clip");
}

int MeshAnimation::find_clip(const std::string& name) const {
    const auto it = std::find(clip_names_.begin(), clip_names_.end(), name);
    return it == clip_names_.end() ? -1 : int(it - clip_names_.begin());
}

double MeshAnimation::duration(int clip) const { return clips_.at(std::size_t(clip)).duration; }

std::vector<Eigen::Affine3d> MeshAnimation::global_transforms(const Clip& clip, double t) const {
    std::vector<Eigen::Affine3d> local(nodes_.size());
    for (std::size_t n = 0; n < nodes_.size(); ++n) local[n] = nodes_[n].rest;
    for (const Channel& ch : clip.channels) {
        // A component the channel does not key keeps the node's rest value.
        const Eigen::Affine3d& rest = nodes_[std::size_t(ch.node)].rest;
        Eigen::Matrix3d rest_rotation, rest_scale;
        rest.computeRotationScaling(&rest_rotation, &rest_scale);
        const V3 translation =
            ch.translation.empty()
                ? V3(rest.translation())
                : interpolate(ch.translation, t, [](const V3& a, const V3& b, double f) {
                      return V3(a + f * (b - a));
                  }).value;
        const V3 scale = ch.scale.empty()
                             ? V3(rest_scale.diagonal())
                             : interpolate(ch.scale, t, [](const V3& a, const V3& b, double f) {
                                   return V3(a + f * (b - a));
                               }).value;
        const Eigen::Quaterniond rotation =
            ch.rotation.empty()
                ? Eigen::Quaterniond(rest_rotation)
                : interpolate(ch.rotation, t,
                              [](const Eigen::Quaterniond& a, const Eigen::Quaterniond& b,
                                 double f) { return a.slerp(f, b); })
                      .value;
        Eigen::Affine3d m = Eigen::Affine3d::Identity();
        m.translate(translation).rotate(rotation).scale(scale);
        local[std::size_t(ch.node)] = m;
    }
    std::vector<Eigen::Affine3d> global(nodes_.size());
    for (std::size_t n = 0; n < nodes_.size(); ++n)
        global[n] =
            nodes_[n].parent < 0 ? local[n] : global[std::size_t(nodes_[n].parent)] * local[n];
    return global;
}

std::vector<double> MeshAnimation::morph_weights(const MorphChannel& channel, double t,
                                                 std::size_t targets) {
    auto mix = [targets](const std::vector<double>& a, const std::vector<double>& b, double f) {
        std::vector<double> w(targets, 0);
        for (std::size_t k = 0; k < targets; ++k) {
            const double wa = k < a.size() ? a[k] : 0, wb = k < b.size() ? b[k] : 0;
            w[k] = wa + f * (wb - wa);
        }
        return w;
    };
    std::vector<double> w = interpolate(channel.weights, t, mix).value;
    w.resize(targets, 0);
    return w;
}

void MeshAnimation::sample(int clip_index, double t, std::vector<V3>& positions) const {
    const Clip& clip = clips_.at(std::size_t(clip_index));
    const std::vector<Eigen::Affine3d> global = global_transforms(clip, t);
    positions.resize(vertex_count_);
    for (const Instance& in : instances_) {
        std::vector<double> weights;
        if (!in.morph_targets.empty())
            for (const MorphChannel& ch : clip.morphs)
                if (ch.mesh_name == in.mesh_name || ch.mesh_name == nodes_[in.node].name)
                    weights = morph_weights(ch, t, in.morph_targets.size());
        std::vector<Eigen::Affine3d> skin(in.bones.size());
        for (std::size_t b = 0; b < in.bones.size(); ++b)
            skin[b] = global[std::size_t(in.bones[b].node)] * in.bones[b].inverse_bind;
        for (std::size_t v = 0; v < in.vertices.size(); ++v) {
            V3 x = in.vertices[v];
            for (std::size_t k = 0; k < weights.size(); ++k)
                x += weights[k] * (in.morph_targets[k][v] - in.vertices[v]);
            V3 out = V3::Zero();
            if (!in.influences.empty() && !in.influences[v].empty()) {
                for (const Influence& i : in.influences[v])
                    out += i.weight * (skin[std::size_t(i.bone)] * x);
            } else {
                out = global[std::size_t(in.node)] * x;
            }
            positions[in.first_vertex + v] = out;
        }
    }
}

}  // namespace tide
