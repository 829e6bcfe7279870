#pragma once
/// The animation stored in a mesh file (glTF 2.0, FBX, ... as assimp reads it): node
/// transforms keyed over time, skinning by bone weights and morph targets, sampled at any
/// time of a clip.
///
/// A vertex of a skinned mesh is at sum_b w_b G_b B_b x (G_b the bone node's global transform
/// at that time, B_b its inverse bind matrix, x the vertex as stored); a vertex of a mesh
/// without bones is at G_n x for each node n that holds the mesh. Morph targets add
/// sum_k w_k (x_k - x) before skinning. Keys are interpolated as assimp hands them over:
/// linear translation and scale, spherical-linear rotation, linear morph weights; before the
/// first key and after the last a channel holds its end value (the clip holds its first and
/// last pose).
#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <filesystem>
#include <string>
#include <vector>

#include "core/types.h"

namespace tide {

class MeshAnimation {
  public:
    /// Reads every mesh, node, bone and clip of `file`. Throws IoError naming the file when
    /// it is missing or unreadable, has no triangles, or no animation clip.
    explicit MeshAnimation(const std::filesystem::path& file);

    /// The clips' names in the file's order (an unnamed clip is "clip_<index>").
    const std::vector<std::string>& clips() const { return clip_names_; }
    /// Index of the clip called `name`, or -1.
    int find_clip(const std::string& name) const;
    /// Length of a clip [s]: its last key's time.
    double duration(int clip) const;

    /// Triangles over the vertices sample() writes, in the file's order.
    const std::vector<Tri>& triangles() const { return triangles_; }
    std::size_t vertex_count() const { return vertex_count_; }
    /// Every vertex of every mesh instance at clip time `t` [s], in the file's coordinates.
    void sample(int clip, double t, std::vector<Eigen::Vector3d>& positions) const;

  private:
    struct Node {
        std::string name;
        int parent = -1;
        Eigen::Affine3d rest = Eigen::Affine3d::Identity();  ///< local transform as stored
    };
    struct Influence {
        int bone = 0;  ///< index into the instance's bones
        double weight = 0;
    };
    struct Bone {
        int node = 0;
        Eigen::Affine3d inverse_bind = Eigen::Affine3d::Identity();
    };
    /// One mesh placed by one node (a mesh held by two nodes is two instances).
    struct Instance {
        int node = 0;
        std::string mesh_name;
        std::size_t first_vertex = 0;
        std::vector<Eigen::Vector3d> vertices;
        std::vector<std::vector<Eigen::Vector3d>> morph_targets;  ///< absolute positions
        std::vector<Bone> bones;
        std::vector<std::vector<Influence>> influences;  ///< per vertex; empty: no skin
    };
    template <class T>
    struct Key {
        double time = 0;  ///< [s]
        T value;
    };
    struct Channel {
        int node = 0;
        std::vector<Key<Eigen::Vector3d>> translation, scale;
        std::vector<Key<Eigen::Quaterniond>> rotation;
    };
    struct MorphChannel {
        std::string mesh_name;
        /// per key: the weight of each target (targets missing from a key weigh 0)
        std::vector<Key<std::vector<double>>> weights;
    };
    struct Clip {
        double duration = 0;  ///< [s]
        std::vector<Channel> channels;
        std::vector<MorphChannel> morphs;
    };

    std::vector<Eigen::Affine3d> global_transforms(const Clip& clip, double t) const;
    static std::vector<double> morph_weights(const MorphChannel& channel, double t,
                                             std::size_t targets);

    std::vector<Node> nodes_;
    std::vector<Instance> instances_;
    std::vector<Clip> clips_;
    std::vector<std::string> clip_names_;
    std::vector<Tri> triangles_;
    std::size_t vertex_count_ = 0;
};

}  // namespace tide
