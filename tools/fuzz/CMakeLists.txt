# libFuzzer targets for the readers of everything a user or a crashed run can hand tide:
# scene files with --set overrides, PLY particle caches and meshes, shot manifests.
# tools/fuzz/run.sh builds their corpora from the presets and a tiny shot, and runs each.
foreach(target scene ply manifest)
    add_executable(fuzz_${target} fuzz_${target}.cpp)
    target_link_libraries(fuzz_${target} PRIVATE tide_pipelines)
    target_compile_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
    target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
endforeach()
