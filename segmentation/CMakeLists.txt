# lungplan::segmentation: lungs, airways, vessels and the risk map from a CT, or imported masks.
add_library(lungplan_segmentation STATIC settings.cpp airways.cpp lungs.cpp segment.cpp import.cpp output.cpp qc.cpp fissures.cpp tracking.cpp unmasked.cpp)
add_library(lungplan::segmentation ALIAS lungplan_segmentation)
lungplan_tsan_uninstrumented(lungplan_segmentation)
target_link_libraries(lungplan_segmentation PUBLIC lungplan::core lungplan::io
  PRIVATE lungplan::draw lungplan::skeleton lungplan_warnings)
