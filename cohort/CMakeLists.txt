# lungplan::cohort: the cohort config, the workflow's config, atlas targets and the atlas.
add_library(lungplan_cohort STATIC cohort.cpp atlas.cpp)
add_library(lungplan::cohort ALIAS lungplan_cohort)
target_link_libraries(lungplan_cohort PUBLIC lungplan::pipeline PRIVATE lungplan::draw lungplan_warnings)
# The workflow (workflow/Snakefile) is found in the source tree unless $LUNGPLAN_WORKFLOW names another.
set_source_files_properties(cohort.cpp PROPERTIES COMPILE_DEFINITIONS "LUNGPLAN_SOURCE_DIR=\"${PROJECT_SOURCE_DIR}\"")
