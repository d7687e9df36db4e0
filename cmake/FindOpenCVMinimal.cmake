# Finds the two OpenCV modules lungplan uses (core, imgproc) from Debian's
# per-module -dev packages, which ship no OpenCVConfig.cmake (that comes with the much larger
# libopencv-dev). Defines the imported target OpenCVMinimal::OpenCVMinimal. PNG files are written
# by libpng directly (segmentation/qc.cpp): imgcodecs links about 120 shared libraries.
find_path(OpenCVMinimal_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4)
foreach(module core imgproc)
  find_library(OpenCVMinimal_${module}_LIBRARY opencv_${module})
  list(APPEND OpenCVMinimal_LIBRARIES ${OpenCVMinimal_${module}_LIBRARY})
endforeach()
include(FindPackageHandleStandardArgs)
find_package_handle_standard_args(OpenCVMinimal REQUIRED_VARS OpenCVMinimal_INCLUDE_DIR
  OpenCVMinimal_core_LIBRARY OpenCVMinimal_imgproc_LIBRARY)
if(OpenCVMinimal_FOUND AND NOT TARGET OpenCVMinimal::OpenCVMinimal)
  add_library(OpenCVMinimal::OpenCVMinimal INTERFACE IMPORTED)
  set_target_properties(OpenCVMinimal::OpenCVMinimal PROPERTIES
    INTERFACE_INCLUDE_DIRECTORIES "${OpenCVMinimal_INCLUDE_DIR}"
    INTERFACE_LINK_LIBRARIES "${OpenCVMinimal_LIBRARIES}")
endif()
