file(GLOB TIDE_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(tide_core STATIC ${TIDE_CORE_SOURCES})
target_include_directories(tide_core PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(tide_core PUBLIC $<$<BOOL:${TIDE_REAL_DOUBLE}>:TIDE_REAL_DOUBLE>
                                            TIDE_VERSION="${PROJECT_VERSION}")
target_link_libraries(tide_core
    PUBLIC Eigen3::Eigen TBB::tbb nlohmann_json::nlohmann_json spdlog::spdlog Threads::Threads
    PRIVATE PNG::PNG assimp::assimp)
target_compile_options(tide_core PRIVATE ${TIDE_FUZZ_COVERAGE})
