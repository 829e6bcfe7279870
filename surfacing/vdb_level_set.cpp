// The only translation unit that includes OpenVDB (its headers are slow to compile).
#include "surfacing/vdb_level_set.h"

#include <openvdb/io/Stream.h>
#include <openvdb/openvdb.h>
#include <openvdb/tools/Interpolation.h>
#include <openvdb/tools/LevelSetFilter.h>
#include <openvdb/tools/ParticlesToLevelSet.h>

#include <cmath>
#include <mutex>
#include <sstream>

#include "core/error.h"
#include "core/files.h"

namespace tide::surfacing {
namespace {

void initialise() {
    static std::once_flag once;
    std::call_once(once, [] { openvdb::initialize(); });
}

/// The particle list interface ParticlesToLevelSet reads: positions and radii of one fluid.
struct FluidParticles {
    using PosType = openvdb::Vec3R;
    std::vector<openvdb::Vec3R> position;
    std::vector<openvdb::Real> radius;
    size_t size() const { return position.size(); }
    void getPos(size_t n, openvdb::Vec3R& xyz) const { xyz = position[n]; }
    void getPosRad(size_t n, openvdb::Vec3R& xyz, openvdb::Real& r) const {
        xyz = position[n];
        r = radius[n];
    }
};

/// Opens `path` for reading and hands the file to `use` (an io::File is not to be copied).
template <class Use>
auto with_vdb(const std::filesystem::path& path, Use&& use) {
    initialise();
    openvdb::io::File file(path.string());
    try {
        file.open();
        auto result = use(file);
        file.close();
        return result;
    } catch (const openvdb::Exception& e) {
        throw IoError(path.string() + ": cannot read as OpenVDB: " + e.what());
    }
}

}  // namespace

void write_fluid_level_sets(const std::filesystem::path& path, const ParticleSet& particles,
                            const std::vector<std::string>& fluids, double voxel_size,
                            double radius_scale, int smoothing,
                            const std::map<std::string, std::string>& metadata) {
    initialise();
    if (!(voxel_size > 0)) throw ConfigError("vdb: voxel size must be > 0");
    const auto* phase = particles.has_scalar("phase") ? &particles.scalar("phase") : nullptr;
    const auto* radius = particles.has_scalar("radius") ? &particles.scalar("radius") : nullptr;
    openvdb::GridPtrVec grids;
    for (std::size_t f = 0; f < fluids.size(); ++f) {
        FluidParticles list;
        for (std::size_t i = 0; i < particles.size(); ++i) {
            if (phase && std::lround((*phase)[i]) != long(f)) continue;
            const Vec3& x = particles.position[i];
            list.position.emplace_back(double(x.x()), double(x.y()), double(x.z()));
            // particlesToSdf skips spheres under 1.5 voxels; a particle is at least that.
            const double r = radius ? double((*radius)[i]) * radius_scale : voxel_size;
            // (a hair above: OpenVDB compares r / voxel with 1.5 after rounding)
            list.radius.push_back(std::max(r, 1.5 * (1 + 1e-6) * voxel_size));
        }
        auto grid = openvdb::createLevelSet<openvdb::FloatGrid>(voxel_size, 3.0);
        grid->setName(fluids[f]);
        if (list.size() > 0) {
            openvdb::tools::particlesToSdf(list, *grid);
            openvdb::tools::LevelSetFilter<openvdb::FloatGrid> filter(*grid);
            for (int pass = 0; pass < smoothing; ++pass) filter.mean(1);
        }
        grids.push_back(grid);
    }
    // Encoded in memory, then written like every tide file (temporary name, fsync, rename).
    std::ostringstream bytes;
    try {
        openvdb::MetaMap meta;
        for (const auto& [key, value] : metadata)
            meta.insertMeta(key, openvdb::StringMetadata(value));
        openvdb::io::Stream(bytes).write(grids, meta);
    } catch (const openvdb::Exception& e) {
        throw IoError(path.string() + ": cannot encode: " + e.what());
    }
    write_text_atomic(path, bytes.str());
}

std::vector<VdbGridInfo> read_vdb_grids(const std::filesystem::path& path) {
    return with_vdb(path, [](openvdb::io::File& file) {
        std::vector<VdbGridInfo> out;
        const openvdb::GridPtrVecPtr grids = file.getGrids();  // owns what the loop reads
        for (const auto& base : *grids) {
            VdbGridInfo info;
            info.name = base->getName();
            info.voxel_size = base->voxelSize()[0];
            info.active_voxels = base->activeVoxelCount();
            info.level_set = base->getGridClass() == openvdb::GRID_LEVEL_SET;
            out.push_back(info);
        }
        return out;
    });
}

std::map<std::string, std::string> read_vdb_metadata(const std::filesystem::path& path) {
    return with_vdb(path, [](openvdb::io::File& file) {
        std::map<std::string, std::string> out;
        const openvdb::MetaMap::Ptr meta = file.getMetadata();
        for (auto it = meta->beginMeta(); it != meta->endMeta(); ++it)
            if (it->second->typeName() == openvdb::StringMetadata::staticTypeName())
                out[it->first] = it->second->str();
        return out;
    });
}

double sample_level_set(const std::filesystem::path& path, const std::string& name,
                        const Vec3& point) {
    auto grid = with_vdb(path, [&](openvdb::io::File& file) {
        return openvdb::gridPtrCast<openvdb::FloatGrid>(file.readGrid(name));
    });
    if (!grid) throw IoError(path.string() + ": no float grid " + name);
    openvdb::tools::GridSampler<openvdb::FloatGrid, openvdb::tools::BoxSampler> sampler(*grid);
    return sampler.wsSample(
        openvdb::Vec3R(double(point.x()), double(point.y()), double(point.z())));
}

}  // namespace tide::surfacing
