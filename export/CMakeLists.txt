# lungplan::export: meshes (surfaces of masks, tubes along plans), assimp files, Slicer markups,
# review images. CGAL stays in decimate.cpp, assimp in write.cpp (reading back only).
add_library(lungplan_export STATIC surface.cpp decimate.cpp fast_decimate.cpp write.cpp trajectory.cpp review.cpp slicer.cpp export.cpp)
add_library(lungplan::export ALIAS lungplan_export)
target_link_libraries(lungplan_export PUBLIC lungplan::core lungplan::planner lungplan::segmentation lungplan::skeleton
  PRIVATE lungplan_warnings CGAL::CGAL assimp::assimp OpenCVMinimal::OpenCVMinimal TBB::tbb)
