# Fuzz targets (libFuzzer, with AddressSanitizer and UndefinedBehaviorSanitizer), a build of its
# own with clang:
#   cmake -S fuzz -B build-fuzz -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang
#   cmake --build build-fuzz -j2
#   build-fuzz/fuzz_nifti -max_total_time=600 fuzz/corpus/nifti   (likewise fuzz_config, fuzz_plan)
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
