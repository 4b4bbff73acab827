# Build the example against an INSTALLED trackcal (not the source tree):
#   cmake -S examples -B build-examples -DCMAKE_PREFIX_PATH=/path/to/prefix
#   cmake --build build-examples
# Set -DPRINT_POSES_STATIC=ON to link libtrackcal-client.a instead of the shared library.
cmake_minimum_required(VERSION 3.16)
project(trackcal_examples LANGUAGES C)

find_package(trackcal 0.1 REQUIRED)
option(PRINT_POSES_STATIC "link the static client library" OFF)

add_executable(print_poses print_poses.c)
set_target_properties(print_poses PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON)
target_compile_options(print_poses PRIVATE -Wall -Wextra)
if(PRINT_POSES_STATIC)
  target_link_libraries(print_poses PRIVATE trackcal::client_static)
else()
  target_link_libraries(print_poses PRIVATE trackcal::client)
endif()
