file(GLOB TIDE_PIPELINE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(tide_pipelines STATIC ${TIDE_PIPELINE_SOURCES})
target_link_libraries(tide_pipelines PUBLIC tide_solvers tide_surfacing tide_render CLI11::CLI11)
target_compile_definitions(tide_pipelines PUBLIC
    TIDE_SCENES_DIR="${PROJECT_SOURCE_DIR}/scenes")

foreach(exe tide tide-sim tide-surface tide-render)
    string(REPLACE "-" "_" src ${exe})
    add_executable(${exe} cmd/${src}.cpp)
    target_link_libraries(${exe} PRIVATE tide_pipelines)
endforeach()
target_compile_options(tide_pipelines PRIVATE ${TIDE_FUZZ_COVERAGE})
