# Thin executables over the stage libraries.
function(lungplan_tool name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE lungplan::pipeline lungplan_warnings ${ARGN})
endfunction()

lungplan_tool(lungplan)
lungplan_tool(lungplan-phantom)
lungplan_tool(lungplan-segment)
lungplan_tool(lungplan-eval)
lungplan_tool(lungplan-skeleton)
lungplan_tool(lungplan-reach)
lungplan_tool(lungplan-plan)
lungplan_tool(lungplan-verify)
