# lungplan::skeleton: Lee thinning, the directed airway tree, the cylinder model and B and P.
add_library(lungplan_skeleton STATIC settings.cpp thinning.cpp tree_builder.cpp bronchi.cpp reach.cpp scope.cpp)
add_library(lungplan::skeleton ALIAS lungplan_skeleton)
lungplan_tsan_uninstrumented(lungplan_skeleton)
target_link_libraries(lungplan_skeleton PUBLIC lungplan::core PRIVATE lungplan_warnings)
