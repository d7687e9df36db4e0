# lungplan::core: geometry, volumes, config schema, files, progress, distance transform,
# morphology. ITK is confined to lungplan::io (core/io.cpp).
add_library(lungplan_core STATIC
  artifacts.cpp
  cli.cpp
  config.cpp
  edt.cpp
  filters.cpp
  fs.cpp
  grid.cpp
  json.cpp
  memory.cpp
  morphology.cpp
  parallel.cpp
  progress.cpp
  provenance.cpp
  robot.cpp
  tissue.cpp
  tree.cpp
)
add_library(lungplan::core ALIAS lungplan_core)
lungplan_tsan_uninstrumented(edt.cpp filters.cpp morphology.cpp)
target_include_directories(lungplan_core PUBLIC ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR}/generated)
target_include_directories(lungplan_core SYSTEM PRIVATE ${XXHASH_INCLUDE_DIR})
target_link_libraries(lungplan_core
  PUBLIC Eigen3::Eigen yaml-cpp nlohmann_json::nlohmann_json CLI11::CLI11 Threads::Threads
  PRIVATE lungplan_warnings TBB::tbb ${XXHASH_LIBRARY})

# ITK stays inside itk_bridge.cpp: its bundled Eigen cannot share a translation unit with the
# system Eigen, and its headers are heavy. The IO factories are registered explicitly there.
add_library(lungplan_itk_bridge STATIC itk_bridge.cpp)
target_include_directories(lungplan_itk_bridge PRIVATE ${PROJECT_SOURCE_DIR})
target_include_directories(lungplan_itk_bridge SYSTEM PRIVATE ${ITK_INCLUDE_DIRS})
target_link_libraries(lungplan_itk_bridge PRIVATE lungplan_warnings ${ITK_LIBRARIES})

add_library(lungplan_io STATIC io.cpp nifti.cpp headers.cpp dicom.cpp)
add_library(lungplan::io ALIAS lungplan_io)
target_link_libraries(lungplan_io PUBLIC lungplan::core PRIVATE lungplan_warnings lungplan_itk_bridge ZLIB::ZLIB TBB::tbb ${LIBDEFLATE_LIBRARY})
# DCMTK reads a DICOM folder, its headers and the chosen series' voxels (dicom.cpp).
target_link_libraries(lungplan_io PRIVATE DCMTK::dcmdata DCMTK::dcmjpeg DCMTK::dcmjpls)
