# lungplan::phantom: the synthetic chest CT with its ground truth, and its scoring tool.
add_library(lungplan_phantom STATIC anatomy.cpp render.cpp phantom.cpp eval.cpp)
add_library(lungplan::phantom ALIAS lungplan_phantom)
target_link_libraries(lungplan_phantom PUBLIC lungplan::core lungplan::io PRIVATE lungplan_warnings)
