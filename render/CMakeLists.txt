# Backends live in their own folders and only they see their third-party library.
file(GLOB TIDE_RENDER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(tide_render STATIC ${TIDE_RENDER_SOURCES})
target_link_libraries(tide_render PUBLIC tide_core)

if(TIDE_WITH_OSMESA)
    file(GLOB TIDE_OSMESA_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/osmesa/*.cpp)
    target_sources(tide_render PRIVATE ${TIDE_OSMESA_SOURCES})
    target_compile_definitions(tide_render PRIVATE TIDE_WITH_OSMESA GL_GLEXT_PROTOTYPES)
    target_link_libraries(tide_render PRIVATE PkgConfig::OSMESA)
endif()

if(TIDE_WITH_EMBREE)
    file(GLOB TIDE_EMBREE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/embree/*.cpp)
    target_sources(tide_render PRIVATE ${TIDE_EMBREE_SOURCES})
    target_compile_definitions(tide_render PRIVATE TIDE_WITH_EMBREE)
    target_link_libraries(tide_render PRIVATE embree TBB::tbb)
endif()
