# Thin executables over the stage libraries.
function(lungplan_tool name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE lungplan::pipeline lungplan_warnings ${ARGN})
endfunction()

# lungplan: one file per subcommand (tools/lungplan/subcommand.hpp).
add_executable(lungplan lungplan/main.cpp lungplan/run.cpp lungplan/status.cpp lungplan/stages.cpp
               lungplan/config_reference.cpp lungplan/provenance.cpp lungplan/adopt.cpp lungplan/cohort.cpp
               lungplan/igtl_serve.cpp lungplan/serve.cpp)
target_link_libraries(lungplan PRIVATE lungplan::pipeline lungplan::cohort lungplan::igtl lungplan::serve
                      lungplan_warnings)
lungplan_tool(lungplan-cohort lungplan::cohort)
lungplan_tool(lungplan-phantom)
lungplan_tool(lungplan-segment)
lungplan_tool(lungplan-eval)
lungplan_tool(lungplan-skeleton)
lungplan_tool(lungplan-reach)
lungplan_tool(lungplan-plan)
lungplan_tool(lungplan-verify)
lungplan_tool(lungplan-export lungplan::igtl)
