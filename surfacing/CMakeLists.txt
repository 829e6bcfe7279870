file(GLOB_RECURSE TIDE_SURFACING_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(tide_surfacing STATIC ${TIDE_SURFACING_SOURCES})
target_link_libraries(tide_surfacing PUBLIC tide_core PRIVATE OpenVDB::openvdb)
