# One test executable per layer, mirroring the tree, so each layer builds and tests alone.
include(GoogleTest)

function(tide_add_tests layer)
    file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${layer}/*.cpp)
    if(NOT sources)
        return()
    endif()
    add_executable(tide_tests_${layer} ${sources})
    target_link_libraries(tide_tests_${layer} PRIVATE ${ARGN} GTest::gtest_main GTest::gmock)
    target_include_directories(tide_tests_${layer} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
    target_compile_definitions(tide_tests_${layer} PRIVATE
        TIDE_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data"
        TIDE_BIN_DIR="${PROJECT_BINARY_DIR}/pipelines"
        TIDE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
    # One local Slurm at a time: the farm tests share its ports.
    set(lock "")
    if(layer STREQUAL "farm")
        set(lock RESOURCE_LOCK slurm)
    endif()
    # LSAN_OPTIONS is read by LeakSanitizer in TIDE_SANITIZE builds only; harmless otherwise.
    gtest_discover_tests(tide_tests_${layer} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900
        ${lock}
        ENVIRONMENT "LSAN_OPTIONS=suppressions=${PROJECT_SOURCE_DIR}/tools/lsan.supp:print_suppressions=0")
endfunction()

tide_add_tests(core tide_core)
tide_add_tests(solvers tide_solvers)
tide_add_tests(surfacing tide_surfacing)
tide_add_tests(render tide_render)
tide_add_tests(pipelines tide_pipelines)
tide_add_tests(farm tide_pipelines)
foreach(layer pipelines farm)
    if(TARGET tide_tests_${layer})
        add_dependencies(tide_tests_${layer} tide tide-sim tide-surface tide-render)
    endif()
endforeach()
