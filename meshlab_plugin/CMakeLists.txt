# The meshlab_filters bridge plugin (issue 9): one generic MeshLab filter
# plugin exposing every filter of the Python registry.
#
#   cmake -S meshlab_plugin -B build \
#         -DMESHLAB_SOURCE_DIR=/path/to/meshlab-2020.09/src \
#         -DVCG_DIR=/path/to/meshlab-2020.09/vcglib \
#         -DMESHLAB_COMMON_LIBRARY=/usr/lib/x86_64-linux-gnu/meshlab/libmeshlab-common.so \
#         -DPython3_EXECUTABLE=/path/to/venv/bin/python
#   cmake --build build
#
# `meshlab-filters meshlab-plugin build` finds all of these itself.
cmake_minimum_required(VERSION 3.13)
project(meshlab_filters_bridge CXX)

set(CMAKE_CXX_STANDARD 14)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_AUTOMOC ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

set(MESHLAB_SOURCE_DIR "" CACHE PATH "MeshLab's src/ directory (with common/interfaces.h)")
set(VCG_DIR "" CACHE PATH "vcglib directory (with vcg/ and wrap/)")
set(MESHLAB_COMMON_LIBRARY "" CACHE FILEPATH "libmeshlab-common.so of the MeshLab that will load the plugin")
set(MESHLAB_SCALAR "float" CACHE STRING "MeshLab's scalar type: float (2020.09) or double (2025.07 'd' builds)")
set(MESHLAB_API "2020" CACHE STRING "MeshLab plugin API: 2020 (MeshLab 2020.09, MeshFilterInterface) or 2025 (MeshLab/pymeshlab 2025.07, FilterPlugin)")
set(MESHLAB_VERSION_STRING "" CACHE STRING "2025 API: the version compiled into the plugin, checked by MeshLab (pymeshlab 2025.7.post1: 2025.07d)")
set(MESHLAB_FILTERS_PYTHON "" CACHE FILEPATH "Python executable of the environment with meshlab_filters (default: Python3_EXECUTABLE)")

foreach(var MESHLAB_SOURCE_DIR VCG_DIR MESHLAB_COMMON_LIBRARY)
  if(NOT ${var})
    message(FATAL_ERROR "${var} is not set (see the top of meshlab_plugin/CMakeLists.txt)")
  endif()
endforeach()
if(MESHLAB_API STREQUAL "2020")
  set(_iface "${MESHLAB_SOURCE_DIR}/common/interfaces.h")
  set(_sources meshlab_filters_bridge.cpp python_embed.cpp)
elseif(MESHLAB_API STREQUAL "2025")
  set(_iface "${MESHLAB_SOURCE_DIR}/common/plugins/interfaces/filter_plugin.h")
  set(_sources meshlab_filters_bridge_2025.cpp python_embed.cpp)
  if(NOT MESHLAB_VERSION_STRING)
    message(FATAL_ERROR "MESHLAB_API=2025 needs MESHLAB_VERSION_STRING (e.g. 2025.07d for pymeshlab 2025.7.post1)")
  endif()
else()
  message(FATAL_ERROR "MESHLAB_API must be 2020 or 2025, got '${MESHLAB_API}'")
endif()
if(NOT EXISTS "${_iface}")
  message(FATAL_ERROR "MESHLAB_SOURCE_DIR=${MESHLAB_SOURCE_DIR}: no ${_iface} (expected MeshLab's src/ directory of the ${MESHLAB_API} API)")
endif()

find_package(Qt5 REQUIRED COMPONENTS Core Gui Widgets OpenGL Xml)
find_package(Python3 REQUIRED COMPONENTS Interpreter Development)
find_package(Eigen3 QUIET NO_MODULE)
find_package(GLEW QUIET)

if(NOT MESHLAB_FILTERS_PYTHON)
  set(MESHLAB_FILTERS_PYTHON "${Python3_EXECUTABLE}")
endif()

add_library(meshlab_filters_bridge MODULE ${_sources})
# MeshLab 2020.09 names its plugins lib<name>.so
set_target_properties(meshlab_filters_bridge PROPERTIES PREFIX "lib" OUTPUT_NAME "filter_meshlab_filters_bridge")
target_compile_definitions(meshlab_filters_bridge PRIVATE
  MESHLAB_SCALAR=${MESHLAB_SCALAR}
  MLF_DEFAULT_PYTHON="${MESHLAB_FILTERS_PYTHON}")
if(MESHLAB_API STREQUAL "2025")
  target_compile_definitions(meshlab_filters_bridge PRIVATE MESHLAB_VERSION=${MESHLAB_VERSION_STRING})
endif()
target_include_directories(meshlab_filters_bridge PRIVATE
  ${CMAKE_CURRENT_SOURCE_DIR} ${MESHLAB_SOURCE_DIR} ${VCG_DIR} ${Python3_INCLUDE_DIRS})
if(TARGET Eigen3::Eigen)
  target_link_libraries(meshlab_filters_bridge PRIVATE Eigen3::Eigen)
elseif(EXISTS /usr/include/eigen3)
  target_include_directories(meshlab_filters_bridge PRIVATE /usr/include/eigen3)
endif()
if(GLEW_FOUND)
  target_include_directories(meshlab_filters_bridge PRIVATE ${GLEW_INCLUDE_DIRS})
endif()
target_link_libraries(meshlab_filters_bridge PRIVATE
  ${MESHLAB_COMMON_LIBRARY} Qt5::Core Qt5::Gui Qt5::Widgets Qt5::OpenGL Qt5::Xml ${Python3_LIBRARIES} ${CMAKE_DL_LIBS})

# Only libpython's own directory goes into the RPATH, and only when it is not a
# system directory: an RPATH into pymeshlab's lib/ makes the GUI load
# pymeshlab's bundled libraries (seen to crash MeshLab).
option(MLF_SKIP_RPATH "No RPATH at all (the pymeshlab target: the host process already has libpython)" OFF)
if(NOT MLF_SKIP_RPATH)
  list(GET Python3_LIBRARIES 0 _pylib)
  get_filename_component(_pylibdir "${_pylib}" DIRECTORY)
  if(NOT _pylibdir MATCHES "^/usr/lib" AND NOT _pylibdir MATCHES "^/lib")
    set_target_properties(meshlab_filters_bridge PROPERTIES BUILD_RPATH "${_pylibdir}" INSTALL_RPATH "${_pylibdir}")
  endif()
else()
  set_target_properties(meshlab_filters_bridge PROPERTIES SKIP_BUILD_RPATH ON INSTALL_RPATH "")
endif()

message(STATUS "meshlab_filters bridge: MeshLab API ${MESHLAB_API} ${MESHLAB_VERSION_STRING}, Python ${Python3_VERSION} (${MESHLAB_FILTERS_PYTHON}), scalar ${MESHLAB_SCALAR}")
