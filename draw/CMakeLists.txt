# lungplan::draw: the drawing kit of every stage that draws (slices, the tree by lobe, titles, PNG).
add_library(lungplan_draw STATIC draw.cpp)
add_library(lungplan::draw ALIAS lungplan_draw)
target_link_libraries(lungplan_draw PUBLIC lungplan::core OpenCVMinimal::OpenCVMinimal
  PRIVATE lungplan_warnings PNG::PNG ZLIB::ZLIB)
