# Finds every third-party library; a missing one stops configuration with the Debian package
# that provides it, so `tools/setup.sh` or a manual `apt-get install` is one step away.
include_guard(GLOBAL)

macro(tide_require pkg debian)
    find_package(${pkg} ${ARGN} QUIET)
    if(NOT ${pkg}_FOUND)
        message(FATAL_ERROR "tide: ${pkg} not found. Install it with: apt-get install ${debian}")
    endif()
endmacro()

tide_require(Eigen3 libeigen3-dev 3.4 NO_MODULE)
tide_require(TBB libtbb-dev)
tide_require(nlohmann_json nlohmann-json3-dev)
tide_require(CLI11 libcli11-dev)
tide_require(spdlog libspdlog-dev)
tide_require(PNG libpng-dev)
tide_require(assimp libassimp-dev)
find_package(Threads REQUIRED)
# Debian ships OpenVDB's Find module, not a config file.
list(APPEND CMAKE_MODULE_PATH /usr/lib/x86_64-linux-gnu/cmake/OpenVDB)
tide_require(OpenVDB "libopenvdb-dev libboost-iostreams-dev")

if(TIDE_WITH_OSMESA)
    find_package(PkgConfig QUIET)
    if(NOT PkgConfig_FOUND)
        message(FATAL_ERROR "tide: pkg-config not found. Install it with: apt-get install pkg-config")
    endif()
    pkg_check_modules(OSMESA QUIET IMPORTED_TARGET osmesa)
    if(NOT OSMESA_FOUND)
        message(FATAL_ERROR "tide: OSMesa not found. Install it with: apt-get install libosmesa6-dev "
                            "(or configure with -DTIDE_WITH_OSMESA=OFF)")
    endif()
endif()

if(TIDE_WITH_EMBREE)
    find_package(embree 3 QUIET)
    if(NOT embree_FOUND)
        message(FATAL_ERROR "tide: Embree 3 not found. Install it with: apt-get install libembree-dev "
                            "(or configure with -DTIDE_WITH_EMBREE=OFF)")
    endif()
endif()

if(TIDE_BUILD_TESTS)
    tide_require(GTest "libgtest-dev libgmock-dev")
endif()
