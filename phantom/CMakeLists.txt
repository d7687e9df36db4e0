# lungplan::phantom: the synthetic chest CT with its ground truth, a CT rendered from expert
# masks (which reads them through the segmentation stage's importer and builds their centreline
# tree with the skeleton stage's code), and the scoring tool.
add_library(lungplan_phantom STATIC settings.cpp anatomy.cpp render.cpp phantom.cpp from_masks.cpp eval.cpp)
add_library(lungplan::phantom ALIAS lungplan_phantom)
lungplan_tsan_uninstrumented(lungplan_phantom)
# Its tissues' HU constants are those of another renderer than render.cpp's, under the same names.
set_source_files_properties(from_masks.cpp PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)
target_link_libraries(lungplan_phantom PUBLIC lungplan::core lungplan::io
                      PRIVATE lungplan::segmentation lungplan::skeleton lungplan_warnings)
