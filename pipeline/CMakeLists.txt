# lungplan::pipeline: the config schema, the workspace and its manifests, and the driver.
add_library(lungplan_pipeline STATIC config.cpp workspace.cpp driver.cpp stages.cpp)
add_library(lungplan::pipeline ALIAS lungplan_pipeline)
target_link_libraries(lungplan_pipeline PUBLIC lungplan::core lungplan::io lungplan::phantom lungplan::segmentation
  lungplan::skeleton lungplan::planner lungplan::export
  PRIVATE lungplan::draw lungplan_warnings)
