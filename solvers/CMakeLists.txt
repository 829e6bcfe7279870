file(GLOB_RECURSE TIDE_SOLVER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(tide_solvers STATIC ${TIDE_SOLVER_SOURCES})
target_link_libraries(tide_solvers PUBLIC tide_core)
