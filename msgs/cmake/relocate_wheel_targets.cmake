# The ROS 2 wheels on PyPI (ros-kilted-*) were built in a manylinux image, and their exported
# rosidl_generator_py targets still name that image's Python headers
# (/opt/python/cp311-cp311/include/python3.11 and its numpy). CMake refuses to generate with
# an include directory that does not exist, so once every target is known, swap each such
# missing entry for this machine's Python and numpy headers. On a ROS install from
# packages nothing matches and nothing changes.
function(liayn_msgs_relocate_wheel_targets)
  get_property(targets DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  foreach(target IN LISTS targets)
    get_target_property(dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT dirs)
      continue()
    endif()
    set(relocated "")
    set(changed FALSE)
    foreach(dir IN LISTS dirs)
      if(dir MATCHES "^/opt/python/" AND NOT EXISTS "${dir}")
        set(changed TRUE)
        if(dir MATCHES "numpy")
          list(APPEND relocated ${Python3_NumPy_INCLUDE_DIRS})
        else()
          list(APPEND relocated ${Python3_INCLUDE_DIRS})
        endif()
      else()
        list(APPEND relocated "${dir}")
      endif()
    endforeach()
    if(changed)
      list(REMOVE_DUPLICATES relocated)
      set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${relocated}")
      message(STATUS "liayn_msgs: ${target}: the wheel's build-image Python headers -> ${relocated}")
    endif()
  endforeach()
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL liayn_msgs_relocate_wheel_targets)
