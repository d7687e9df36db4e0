# Fuzz targets (libFuzzer, with AddressSanitizer and UndefinedBehaviorSanitizer), a build of its
# own with clang:
#   cmake -S fuzz -B build-fuzz -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang
#   cmake --build build-fuzz -j2
#   build-fuzz/fuzz_nifti -max_total_time=600 fuzz/corpus/nifti   (likewise fuzz_config, fuzz_plan, fuzz_dicom)
# Each compiles only the sources its reader needs, so that the build stays small.
cmake_minimum_required(VERSION 3.20)
project(lungplan_fuzz LANGUAGES C CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()
find_program(LUNGPLAN_CCACHE ccache)
if(LUNGPLAN_CCACHE)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${LUNGPLAN_CCACHE})
endif()
get_filename_component(SRC ${CMAKE_CURRENT_SOURCE_DIR}/.. ABSOLUTE)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(TBB REQUIRED)
find_package(ZLIB REQUIRED)
find_library(XXHASH_LIBRARY xxhash REQUIRED)
find_library(LIBDEFLATE_LIBRARY deflate REQUIRED)
set(SAN -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
file(MAKE_DIRECTORY ${CMAKE_BINARY_DIR}/generated/core)
configure_file(${SRC}/core/version.hpp.in ${CMAKE_BINARY_DIR}/generated/core/version.hpp @ONLY)

function(lungplan_fuzzer name)
  add_executable(${name} ${ARGN})
  target_include_directories(${name} PRIVATE ${SRC} ${CMAKE_BINARY_DIR}/generated)
  target_compile_options(${name} PRIVATE ${SAN})
  target_link_options(${name} PRIVATE ${SAN})
  target_link_libraries(${name} PRIVATE Eigen3::Eigen yaml-cpp nlohmann_json::nlohmann_json CLI11::CLI11 TBB::tbb
    ZLIB::ZLIB ${LIBDEFLATE_LIBRARY} ${XXHASH_LIBRARY})
endfunction()

set(CORE ${SRC}/core/fs.cpp ${SRC}/core/json.cpp ${SRC}/core/grid.cpp ${SRC}/core/parallel.cpp ${SRC}/core/progress.cpp)
lungplan_fuzzer(fuzz_nifti fuzz_nifti.cpp ${SRC}/core/nifti.cpp ${CORE})
# The run config's sections are declared beside each library's settings.
set(SETTINGS ${SRC}/core/robot.cpp ${SRC}/phantom/settings.cpp ${SRC}/segmentation/settings.cpp
  ${SRC}/skeleton/settings.cpp ${SRC}/planner/settings.cpp ${SRC}/export/settings.cpp)
lungplan_fuzzer(fuzz_config fuzz_config.cpp ${SRC}/core/config.cpp ${SRC}/pipeline/config.cpp ${SRC}/core/cli.cpp
  ${SETTINGS} ${CORE})
lungplan_fuzzer(fuzz_plan fuzz_plan.cpp ${SRC}/planner/plan.cpp ${SRC}/planner/kinematics.cpp ${CORE})
# The DICOM folder reader: DCMTK for the headers and the voxels (core/dicom.cpp, with the
# sanitizers). core/io.cpp, round it, calls ITK (core/itk_bridge.cpp) for the other formats;
# Debian's ITK 5.2 headers refuse any compiler but GCC (itk_compiler_detection.h), so the bridge is
# compiled by g++ without the sanitizers, as the ITK libraries are.
find_package(ITK 5.2 REQUIRED COMPONENTS ITKCommon ITKIOImageBase ITKIONIFTI ITKIONRRD ITKIOMeta ITKImageGrid)
find_package(DCMTK REQUIRED CONFIG)
find_program(LUNGPLAN_GXX g++ REQUIRED)
set(bridge_flags -std=c++20 -O1 -g -fPIC -I${SRC})
foreach(d ${ITK_INCLUDE_DIRS})
  if(NOT d STREQUAL "/usr/include")  # g++'s own; as -isystem it breaks #include_next
    list(APPEND bridge_flags -isystem ${d})
  endif()
endforeach()
set(bridge ${CMAKE_BINARY_DIR}/itk_bridge_gxx.o)
add_custom_command(OUTPUT ${bridge}
  COMMAND ${LUNGPLAN_GXX} ${bridge_flags} -c ${SRC}/core/itk_bridge.cpp -o ${bridge}
  DEPENDS ${SRC}/core/itk_bridge.cpp ${SRC}/core/itk_bridge.hpp
  COMMENT "g++: core/itk_bridge.cpp (ITK's headers take GCC only)" VERBATIM)
lungplan_fuzzer(fuzz_dicom fuzz_dicom.cpp ${SRC}/core/io.cpp ${SRC}/core/nifti.cpp ${SRC}/core/headers.cpp ${SRC}/core/provenance.cpp
  ${SRC}/core/dicom.cpp ${bridge} ${CORE})
target_link_libraries(fuzz_dicom PRIVATE ${ITK_LIBRARIES} DCMTK::dcmdata DCMTK::dcmjpeg DCMTK::dcmjpls)
