# Builds the example against an installed itertag:
#   cmake -S examples -B build -DCMAKE_PREFIX_PATH=/usr/local && cmake --build build
cmake_minimum_required(VERSION 3.16)
project(itertag_example CXX)
find_package(itertag REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
add_executable(itertag-detect-example detect.cpp)
target_link_libraries(itertag-detect-example PRIVATE itertag::itertag ${OpenCV_LIBS})
target_include_directories(itertag-detect-example PRIVATE ${OpenCV_INCLUDE_DIRS})
set_target_properties(itertag-detect-example PROPERTIES
  CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON
  BUILD_RPATH "${itertag_DIR}/../..")
