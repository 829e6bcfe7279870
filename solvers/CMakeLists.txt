file(GLOB_RECURSE TIDE_SOLVER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(REMOVE_ITEM TIDE_SOLVER_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/sph/hull_cgal.cpp)
# CGAL (the reference convex hull) in one object library, so its flags (-frounding-math) and
# its compile cost stay in that one file.
find_package(CGAL REQUIRED)
add_library(tide_cgal_hull OBJECT sph/hull_cgal.cpp)
target_link_libraries(tide_cgal_hull PRIVATE tide_core CGAL::CGAL)
add_library(tide_solvers STATIC ${TIDE_SOLVER_SOURCES} $<TARGET_OBJECTS:tide_cgal_hull>)
target_link_libraries(tide_solvers PUBLIC tide_core PRIVATE $<LINK_ONLY:CGAL::CGAL>)
