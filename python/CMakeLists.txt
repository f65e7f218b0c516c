# The Python module `kgpose` (pybind11; Debian's pybind11-dev): <build>/python/kgpose.*.so, imported with
# PYTHONPATH=<build>/python, or installed into the interpreter's site-packages by `cmake --install`. Built for
# Debian's /usr/bin/python3 unless Python_EXECUTABLE is given.
if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python_EXECUTABLE /usr/bin/python3)
endif()
set(PYBIND11_FINDPYTHON ON)
find_package(Python COMPONENTS Interpreter Development.Module)
find_package(pybind11 CONFIG)
if(NOT pybind11_FOUND OR NOT Python_FOUND)
  message(STATUS "kgpose: no pybind11 or Python development files; the Python module is not built")
  return()
endif()
pybind11_add_module(kgpose_python kgpose_module.cpp)
set_target_properties(kgpose_python PROPERTIES OUTPUT_NAME kgpose LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/python)
target_link_libraries(kgpose_python PRIVATE kg_eval)
install(TARGETS kgpose_python LIBRARY DESTINATION ${Python_SITEARCH})
set(KG_PYTHON_MODULE_BUILT ON PARENT_SCOPE)
set(KG_PYTHON_EXECUTABLE ${Python_EXECUTABLE} PARENT_SCOPE)
