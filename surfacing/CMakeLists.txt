file(GLOB_RECURSE TIDE_SURFACING_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(tide_surfacing STATIC ${TIDE_SURFACING_SOURCES})
target_link_libraries(tide_surfacing PUBLIC tide_core PRIVATE OpenVDB::openvdb)
if(TIDE_SANITIZE)
    # oneTBB's concurrent_hash_map, inside OpenVDB's tree accessors, keeps small-integer
    # sentinels in its node pointers and downcasts them: UBSan's alignment check reports that
    # in the system headers. The rest of UBSan and ASan stay on for this file.
    set_source_files_properties(vdb_level_set.cpp PROPERTIES COMPILE_OPTIONS -fno-sanitize=alignment)
endif()
