cmake_minimum_required(VERSION 3.20)
# ITK's CMake config needs the C language enabled.
project(lungplan VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(LUNGPLAN_WERROR "Treat warnings as errors" OFF)
option(LUNGPLAN_BUILD_TESTS "Build the unit and CLI tests" ON)
option(LUNGPLAN_BUILD_BENCH "Build the benchmarks" ON)
# Unity (jumbo) builds for one-off builds from nothing (CI, the sanitizer builds): sources of a
# target compiled eight to a translation unit, so the heavy headers are parsed once per eight
# (the ASan build 10.4 to 7.1 min on 2 cores). Off for development, where one changed file should
# recompile alone. A source whose file-local names clash with a neighbour's opts out
# (SKIP_UNITY_BUILD_INCLUSION, with its reason).
option(LUNGPLAN_UNITY "Unity build (eight sources to a translation unit)" OFF)
if(LUNGPLAN_UNITY)
  set(CMAKE_UNITY_BUILD ON)
  set(CMAKE_UNITY_BUILD_BATCH_SIZE 8)
endif()
# The ThreadSanitizer build (scripts/tsan): everything instrumented but the compute kernels that
# only ever run as parallel loops over disjoint slices (lungplan_tsan_uninstrumented below), and
# parallel loops on a pool of std::threads instead of TBB, whose uninstrumented hand-offs TSan
# cannot see.
option(LUNGPLAN_TSAN "Build for ThreadSanitizer" OFF)
if(LUNGPLAN_TSAN)
  add_compile_definitions(LUNGPLAN_TSAN)
  add_compile_options(-fsanitize=thread)
  add_link_options(-fsanitize=thread)
endif()
# Left out of TSan's instrumentation (its checks cost these 20-40x): the phantom's, the
# segmentation's and the skeleton's volume kernels and core's filters, distance transform and
# morphology. Their threads only ever run core's parallel_for bodies on disjoint slices of a
# volume, which stays instrumented, as are the planner, the export, the pipeline and the cohort,
# where threads share state. TSan reports a race only between instrumented accesses, so this
# hides no report elsewhere and adds none.
function(lungplan_tsan_uninstrumented)
  if(LUNGPLAN_TSAN)
    foreach(t ${ARGN})
      if(TARGET ${t})
        target_compile_options(${t} PRIVATE -fno-sanitize=thread)
      else()
        set_source_files_properties(${t} PROPERTIES COMPILE_OPTIONS -fno-sanitize=thread)
      endif()
    endforeach()
  endif()
endfunction()

find_program(LUNGPLAN_CCACHE ccache)
if(LUNGPLAN_CCACHE AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  set(CMAKE_C_COMPILER_LAUNCHER ${LUNGPLAN_CCACHE})
  set(CMAKE_CXX_COMPILER_LAUNCHER ${LUNGPLAN_CCACHE})
endif()

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

# Warnings for our own targets only (third-party headers are included as SYSTEM).
add_library(lungplan_warnings INTERFACE)
target_compile_options(lungplan_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow
  -Wno-missing-field-initializers -Wnon-virtual-dtor -Wcast-align -Wunused -Woverloaded-virtual
  # GCC 12 reports a false overlap in libstdc++'s string concatenation (GCC bug 105329).
  $<$<CXX_COMPILER_ID:GNU>:-Wno-restrict>
  $<$<BOOL:${LUNGPLAN_WERROR}>:-Werror>)

find_package(Threads REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(TBB REQUIRED)
find_package(ZLIB REQUIRED)
find_package(PNG REQUIRED)  # the QC and review images (segmentation/qc.cpp)
find_library(LIBDEFLATE_LIBRARY deflate REQUIRED)  # whole-buffer gzip for NIfTI (core/nifti.cpp)
list(APPEND CMAKE_MODULE_PATH ${PROJECT_SOURCE_DIR}/cmake)
find_package(OpenCVMinimal REQUIRED)
find_package(ITK 5.2 REQUIRED COMPONENTS ITKCommon ITKIOImageBase ITKIONIFTI
  ITKIONRRD ITKIOMeta ITKImageGrid)
find_package(CGAL REQUIRED)
find_package(assimp REQUIRED)
find_package(ompl REQUIRED)
# OpenIGTLink 1.11 (Debian's libopenigtlink-dev, whose CMake config sets only variables): the plans
# to 3D Slicer and robot controllers (export/igtl.cpp).
find_path(OPENIGTLINK_INCLUDE_DIR igtlMessageBase.h PATH_SUFFIXES openigtlink REQUIRED)
find_library(OPENIGTLINK_LIBRARY OpenIGTLink REQUIRED)
add_library(OpenIGTLink::OpenIGTLink INTERFACE IMPORTED)
target_include_directories(OpenIGTLink::OpenIGTLink SYSTEM INTERFACE ${OPENIGTLINK_INCLUDE_DIR})
target_link_libraries(OpenIGTLink::OpenIGTLink INTERFACE ${OPENIGTLINK_LIBRARY} Threads::Threads)
# DCMTK 3.6.7 (Debian's libdcmtk-dev): a DICOM folder's headers and voxels (core/dicom.cpp: dcmdata,
# with the JPEG and JPEG-LS decoders of dcmjpeg and dcmjpls) and the masks as a DICOM SEG
# (export/dicom_seg.cpp, dcmseg).
find_package(DCMTK REQUIRED CONFIG)
# cpp-httplib 0.11 (Debian's libcpp-httplib-dev: a header and a shared library, with pkg-config):
# lungplan serve's HTTP (serve/http.cpp).
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
find_path(XXHASH_INCLUDE_DIR xxhash.h REQUIRED)
find_library(XXHASH_LIBRARY xxhash REQUIRED)

configure_file(core/version.hpp.in ${CMAKE_BINARY_DIR}/generated/core/version.hpp @ONLY)

add_subdirectory(core)
add_subdirectory(draw)
add_subdirectory(phantom)
add_subdirectory(segmentation)
add_subdirectory(skeleton)
add_subdirectory(planner)
add_subdirectory(export)
add_subdirectory(pipeline)
add_subdirectory(cohort)
add_subdirectory(serve)
add_subdirectory(tools)

if(LUNGPLAN_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(LUNGPLAN_BUILD_BENCH)
  add_subdirectory(bench)
endif()
