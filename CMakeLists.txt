cmake_minimum_required(VERSION 3.25)
project(trackcal VERSION 0.1.0 LANGUAGES C)

set(CMAKE_C_STANDARD 17)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/lib)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

option(TRACKCAL_WERROR "Treat warnings as errors" OFF)
option(TRACKCAL_SANITIZE "Build with AddressSanitizer and UBSan" OFF)

add_compile_definitions(_POSIX_C_SOURCE=200809L _DEFAULT_SOURCE)
add_compile_options(-Wall -Wextra -Wshadow -Wstrict-prototypes -Wmissing-prototypes
                    -Wformat=2 -Wvla -Wpointer-arith -Wno-unused-parameter)
if(TRACKCAL_WERROR)
  add_compile_options(-Werror)
endif()
if(TRACKCAL_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(PkgConfig REQUIRED)
pkg_check_modules(LAPACKE REQUIRED IMPORTED_TARGET lapacke)
pkg_check_modules(SERIALPORT REQUIRED IMPORTED_TARGET libserialport)
pkg_check_modules(CHECK REQUIRED IMPORTED_TARGET check)
find_library(MATH_LIB m REQUIRED)

include_directories(${PROJECT_SOURCE_DIR}/include ${PROJECT_SOURCE_DIR}/src)

# One static library per layer; sources are globbed so adding a module is
# adding a file. Dependency direction: tools/daemon -> everything, core -> LAPACK.
function(trackcal_library name dir)
  file(GLOB srcs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/${dir}/*.c)
  if(srcs)
    add_library(${name} STATIC ${srcs})
  else()
    add_library(${name} INTERFACE)
  endif()
endfunction()

trackcal_library(tcal core)           # the pure calibration core
trackcal_library(tcalio io)           # file formats around the core
trackcal_library(tcalphys physics)    # EM field model (emulator, sim device)
trackcal_library(tcaldev devices)     # device lexers + start-up state machines
trackcal_library(tcaltransport transport)
trackcal_library(tcalproto proto)     # native wire protocol codec
trackcal_library(tcalsim sim)         # emulator pieces shared by tcal-sim and tests
trackcal_library(trackcal-client client)

get_target_property(_t tcal TYPE)
if(NOT _t STREQUAL "INTERFACE_LIBRARY")
  target_link_libraries(tcal PUBLIC PkgConfig::LAPACKE ${MATH_LIB})
endif()

set(TRACKCAL_ALL_LIBS tcalsim tcaldev tcaltransport trackcal-client tcalproto tcalio tcalphys tcal
    PkgConfig::SERIALPORT PkgConfig::LAPACKE ${MATH_LIB})

# Every src/tools/NAME.c is the executable NAME.
file(GLOB tool_srcs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/tools/*.c)
foreach(src ${tool_srcs})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE ${TRACKCAL_ALL_LIBS})
endforeach()

file(GLOB daemon_srcs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/daemon/*.c)
if(daemon_srcs)
  add_executable(trackcald ${daemon_srcs})
  target_link_libraries(trackcald PRIVATE ${TRACKCAL_ALL_LIBS})
endif()

# Benchmark programs: every bench/NAME.c is the executable NAME (figures in the README).
file(GLOB bench_srcs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/bench/*.c)
foreach(src ${bench_srcs})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE ${TRACKCAL_ALL_LIBS})
endforeach()

enable_testing()
add_subdirectory(tests)
