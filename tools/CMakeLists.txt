file(GLOB TIDE_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench/*.cpp)
add_executable(tide-bench ${TIDE_BENCH_SOURCES})
target_link_libraries(tide-bench PRIVATE tide_pipelines)
