cmake_minimum_required(VERSION 3.25)
project(tide VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
    set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(TIDE_REAL_DOUBLE "Real = double (OFF: Real = float)" ON)
option(TIDE_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(TIDE_WITH_OSMESA "Build the OSMesa (llvmpipe) preview render backend" ON)
option(TIDE_WITH_EMBREE "Build the Embree path-tracing render backend" ON)
option(TIDE_BUILD_TESTS "Build the test suite" ON)
option(TIDE_FUZZ "Build the libFuzzer targets of tools/fuzz (clang; implies TIDE_SANITIZE)" OFF)
option(TIDE_NATIVE "Optimise for this machine's CPU (-march=native; the binaries may not run on another CPU)" ON)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/tools/cmake)
include(TideDependencies)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
    set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

add_compile_options(-Wall -Wextra -Wno-unused-parameter)
# `#pragma omp simd` marks the loops whose sums may be vectorised (a vector sum adds in
# another order than the loop); no OpenMP runtime. sqrt never sets errno, so it vectorises.
add_compile_options(-fopenmp-simd -fno-math-errno)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
    # GCC 12 reports false -Wrestrict positives inside std::string (GCC bug 105329).
    add_compile_options(-Wno-restrict)
endif()
if(TIDE_NATIVE)
    # The solvers' loops gain about a fifth from the CPU's vector width and fused multiply-add
    # (the SPH dam break: 1.07 M -> 1.25 M particle-steps/s on this machine's AVX-512).
    add_compile_options(-march=native)
endif()
if(TIDE_FUZZ)
    if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
        message(FATAL_ERROR "TIDE_FUZZ needs clang (libFuzzer): configure with CXX=clang++")
    endif()
    set(TIDE_SANITIZE ON)
    # Coverage for the fuzzers in the readers (core, pipelines) only: in the solvers' loops
    # it would slow the sanitizer test suite tenfold. The fuzz targets link libFuzzer's main.
    set(TIDE_FUZZ_COVERAGE -fsanitize=fuzzer-no-link)
endif()
if(TIDE_SANITIZE)
    add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
    # (the sanitizers' checks keep `omp simd` loops from vectorising; clang would warn of each)
    if(CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
        add_compile_options(-Wno-pass-failed)
    endif()
    add_link_options(-fsanitize=address,undefined)
endif()

# Layer order: core <- solvers, surfacing, render <- pipelines <- tools.
add_subdirectory(core)
add_subdirectory(solvers)
add_subdirectory(surfacing)
add_subdirectory(render)
add_subdirectory(pipelines)
add_subdirectory(tools)
if(TIDE_BUILD_TESTS)
    enable_testing()
    add_subdirectory(tests)
endif()
