# lungplan::serve: the planning station behind `lungplan serve` (docs/serve.md). cpp-httplib
# (Debian's libcpp-httplib-dev, pkg-config) stays in http.cpp.

# The page, its script and style, compiled in (serve/page/*; re-run when they change).
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/page/index.html LUNGPLAN_STATION_HTML)
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/page/station.js LUNGPLAN_STATION_JS)
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/page/station.css LUNGPLAN_STATION_CSS)
configure_file(page/assets.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/station_assets.cpp @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS page/index.html page/station.js page/station.css)

add_library(lungplan_serve STATIC station.cpp http.cpp access.cpp ${CMAKE_CURRENT_BINARY_DIR}/station_assets.cpp)
add_library(lungplan::serve ALIAS lungplan_serve)
target_link_libraries(lungplan_serve PUBLIC lungplan::pipeline PRIVATE lungplan::igtl lungplan_warnings PkgConfig::HTTPLIB
  Threads::Threads)
