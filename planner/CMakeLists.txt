# lungplan::planner: collision by distance transform, needle kinematics, the backward planner
# (and the forward baseline), plan files and the independent verifier. OMPL stays in the
# planners' own .cpp files.
add_library(lungplan_planner STATIC settings.cpp environment.cpp forest.cpp aims.cpp shots.cpp kinematics.cpp plan.cpp counters.cpp search.cpp sphere_index.cpp backward.cpp verify.cpp ct_check.cpp margin.cpp polish.cpp
  targets.cpp batch.cpp forward.cpp needle.cpp sweep.cpp planner.cpp)
add_library(lungplan::planner ALIAS lungplan_planner)
target_link_libraries(lungplan_planner PUBLIC lungplan::core lungplan::io lungplan::skeleton
  PRIVATE lungplan_warnings ${OMPL_LIBRARIES} Threads::Threads)
target_include_directories(lungplan_planner SYSTEM PRIVATE ${OMPL_INCLUDE_DIRS})
