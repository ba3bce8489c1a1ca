# Loaded through CMAKE_PROJECT_INCLUDE when msg_defs is built against ROS 2 wheels from PyPI.
# The wheels' exported rosidl Python targets name the wheel builder's include dirs
# (/opt/python/...), which do not exist here; drop them and add this interpreter's own before
# CMake generates. A native ROS install never loads this file.
function(_dsposer_fix_pip_ros_targets)
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
  get_directory_property(_targets DIRECTORY "${CMAKE_SOURCE_DIR}" IMPORTED_TARGETS)
  foreach(_t IN LISTS _targets)
    get_target_property(_dirs ${_t} INTERFACE_INCLUDE_DIRECTORIES)
    if(_dirs AND "${_dirs}" MATCHES "/opt/python/")
      list(FILTER _dirs EXCLUDE REGEX "^/opt/python/")
      list(APPEND _dirs ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
      list(REMOVE_DUPLICATES _dirs)
      set_target_properties(${_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_dirs}")
    endif()
  endforeach()
endfunction()
cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _dsposer_fix_pip_ros_targets)
