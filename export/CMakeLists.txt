# lungplan::export: meshes (surfaces of masks, tubes along plans), mesh files, Slicer markups and
# scene, review images and pages, DICOM SEG. CGAL stays in decimate.cpp, assimp in write.cpp (reading
# back only), DCMTK in dicom_seg.cpp.

# The review page's script and style, compiled in (export/page/*; re-run when they change).
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/page/viewer.js LUNGPLAN_VIEWER_JS)
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/page/page.css LUNGPLAN_PAGE_CSS)
configure_file(page/assets.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/page_assets.cpp @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS page/viewer.js page/page.css)

add_library(lungplan_export STATIC settings.cpp surface.cpp decimate.cpp fast_decimate.cpp write.cpp trajectory.cpp review.cpp
  slicer.cpp page.cpp browser.cpp dicom_seg.cpp export.cpp ${CMAKE_CURRENT_BINARY_DIR}/page_assets.cpp)
add_library(lungplan::export ALIAS lungplan_export)
# three.js as scripts/setup vendors it from npm (found at run time; $LUNGPLAN_THREE_DIR overrides).
target_compile_definitions(lungplan_export PRIVATE
  LUNGPLAN_THREE_DIR="${PROJECT_SOURCE_DIR}/third_party/npm/node_modules/three")
target_link_libraries(lungplan_export PUBLIC lungplan::core lungplan::planner lungplan::skeleton OpenCVMinimal::OpenCVMinimal
  PRIVATE lungplan::draw lungplan_warnings CGAL::CGAL assimp::assimp DCMTK::dcmseg TBB::tbb)

# OpenIGTLink (igtl.cpp): only lungplan-export, lungplan igtl-serve and their tests link it.
add_library(lungplan_igtl STATIC igtl.cpp)
add_library(lungplan::igtl ALIAS lungplan_igtl)
target_link_libraries(lungplan_igtl PUBLIC lungplan::export PRIVATE lungplan_warnings OpenIGTLink::OpenIGTLink)
