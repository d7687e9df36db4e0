find_package(GTest REQUIRED)
include(GoogleTest)

add_library(lungplan_test_helpers STATIC helpers.cpp)
target_link_libraries(lungplan_test_helpers PUBLIC GTest::gtest lungplan::core)
target_compile_definitions(lungplan_test_helpers PUBLIC
  LUNGPLAN_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}"
  LUNGPLAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  LUNGPLAN_TEST_TMP="${CMAKE_BINARY_DIR}/test-tmp")
file(MAKE_DIRECTORY ${CMAKE_BINARY_DIR}/test-tmp)

# ctest runs the tests it knows to be long first (its cost file, written after each run); a fresh
# build has no cost file, so it is seeded from tests/costs.txt (measured) and the long tests do not
# start last and run on alone. ctest keeps the file up to date from then on. The sanitized build
# (scripts/sanitize) has its own costs: its one-thread tests slow down the most.
set(LUNGPLAN_TEST_COSTS ${CMAKE_CURRENT_SOURCE_DIR}/costs.txt CACHE FILEPATH "measured test costs to seed ctest's")
set(cost_file ${CMAKE_BINARY_DIR}/Testing/Temporary/CTestCostData.txt)
if(NOT EXISTS ${cost_file} AND EXISTS ${LUNGPLAN_TEST_COSTS})
  file(STRINGS ${LUNGPLAN_TEST_COSTS} cost_lines REGEX "^[^#]")
  list(TRANSFORM cost_lines REPLACE "^([^ ]+) ([0-9.]+)$" "\\1 1 \\2")
  list(JOIN cost_lines "\n" cost_text)
  file(WRITE ${cost_file} "${cost_text}\n---\n")
endif()

# The small phantom's workspace through reach, made once per ctest run for the tests on the small
# phantom (test::small_run in test_pipeline.cpp, test_plan_stage.cpp and others copies it instead
# of running the phantom, segmentation, skeleton and reach again in each test; under the
# sanitizers those take most of a minute). It is made afresh each
# time, so a new build never plans on an older build's masks.
set(small_dir ${CMAKE_BINARY_DIR}/test-tmp/small-phantom)
file(WRITE ${small_dir}.yaml "workspace: small-phantom\ninput:\n  phantom: {seed: 3, preset: small}\n")
add_test(NAME Fixture.SmallPhantomWorkspace
  COMMAND /bin/sh -c "rm -rf \"$1\" && exec \"$2\" run \"$1.yaml\" --until reach -q" sh ${small_dir}
          ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}/lungplan)
set_tests_properties(Fixture.SmallPhantomWorkspace PROPERTIES LABELS pipeline TIMEOUT 600
  FIXTURES_SETUP small_workspace)

# One test program per stage, labelled with the stage (ctest -L core, -L planner, ...).
function(lungplan_test label)
  set(target test_${label})
  add_executable(${target} ${ARGN})
  target_link_libraries(${target} PRIVATE lungplan_test_helpers GTest::gtest_main lungplan_warnings
    lungplan::pipeline)
  set(extra)
  if(label STREQUAL "pipeline" OR label STREQUAL "plan" OR label STREQUAL "threads" OR label STREQUAL "igtl" OR label STREQUAL "ctcheck")
    set(extra FIXTURES_REQUIRED small_workspace ENVIRONMENT LUNGPLAN_SMALL_WORKSPACE=${small_dir})
  endif()
  gtest_discover_tests(${target} PROPERTIES LABELS ${label} ${extra} DISCOVERY_TIMEOUT 60)
  # The CLI tests run the executables.
  add_dependencies(${target} lungplan lungplan-phantom lungplan-segment lungplan-eval lungplan-skeleton
    lungplan-reach lungplan-plan lungplan-verify lungplan-export)
endfunction()

lungplan_test(core test_config.cpp test_io.cpp test_edt.cpp test_morphology.cpp)
lungplan_test(phantom test_phantom.cpp)
lungplan_test(segmentation test_segmentation.cpp)
lungplan_test(skeleton test_skeleton.cpp test_scope.cpp)
lungplan_test(planner test_planner.cpp)
lungplan_test(export test_export.cpp test_dicom_seg.cpp)
target_link_libraries(test_export PRIVATE DCMTK::dcmseg)
lungplan_test(pipeline test_pipeline.cpp)
lungplan_test(plan test_plan_stage.cpp)
lungplan_test(threads test_threads.cpp)
lungplan_test(igtl test_igtl.cpp)
target_link_libraries(test_igtl PRIVATE lungplan::igtl OpenIGTLink::OpenIGTLink)
lungplan_test(ctcheck test_ct_check.cpp test_self_checks.cpp)
lungplan_test(serve test_serve.cpp)
# The cohort's expansion (its Snakemake and Slurm runs: tests/cohort/check.py, Cohort.* below).
lungplan_test(cohort_expansion test_cohort.cpp)
target_link_libraries(test_cohort_expansion PRIVATE lungplan::cohort)
target_link_libraries(test_serve PRIVATE lungplan::serve)

# What scripts/tsan builds: the threaded tests, the pipeline tests (a few of which it runs) and
# every executable (the cohort's among them).
add_custom_target(lungplan_threaded_tests)
add_dependencies(lungplan_threaded_tests test_threads test_pipeline test_plan lungplan-cohort)

# Hostile inputs and faults (tests/hostile/run.py): broken volumes, configs, targets and plan
# files, two runs on one workspace, signals, each thrown at the real executables.
add_test(NAME Hostile.InputsAndFaults
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/hostile/run.py --bin ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
          --work ${CMAKE_BINARY_DIR}/test-tmp/hostile)
set_tests_properties(Hostile.InputsAndFaults PROPERTIES LABELS hostile TIMEOUT 900)

# Golden artifacts (tests/golden/check.py): the small phantom through every stage with one thread
# and fixed seeds, every artifact's content compared with tests/golden/phantom.json. A refactoring
# leaves them all as they are.
add_test(NAME Golden.PhantomArtifacts
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/golden/check.py --bin ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
          --work ${CMAKE_BINARY_DIR}/test-tmp/golden)
set_tests_properties(Golden.PhantomArtifacts PROPERTIES LABELS golden TIMEOUT 900 FIXTURES_SETUP golden_workspace)

# The planning station (lungplan serve) on a copy of the small phantom's workspace: its page in
# headless Chromium (click, plan, drag, save; tests/serve/page.py), hostile clients
# (tests/serve/hostile.py: 1000 malformed requests, 20 clients at once, dropped streams), who may
# ask it anything (tests/serve/security.py: token, Host, Origin, content type, TLS, the patient's
# identifiers), other sites' pages in Chromium (tests/serve/cross_site.py) and SIGKILLs during
# saves and a full disk (tests/serve/faults.py).
add_test(NAME Serve.PageInChromium
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/serve/page.py --bin ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
          --workspace ${small_dir} --work ${CMAKE_BINARY_DIR}/test-tmp/serve-page)
add_test(NAME Serve.HostileClients
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/serve/hostile.py --bin ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
          --workspace ${small_dir} --work ${CMAKE_BINARY_DIR}/test-tmp/serve-hostile)
add_test(NAME Serve.Security
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/serve/security.py --bin ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
          --workspace ${small_dir} --work ${CMAKE_BINARY_DIR}/test-tmp/serve-security)
add_test(NAME Serve.CrossSiteInChromium
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/serve/cross_site.py --bin ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
          --workspace ${small_dir} --work ${CMAKE_BINARY_DIR}/test-tmp/serve-cross-site)
add_test(NAME Serve.FaultsWhileSaving
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/serve/faults.py --bin ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
          --workspace ${small_dir} --work ${CMAKE_BINARY_DIR}/test-tmp/serve-faults)
set_tests_properties(Serve.PageInChromium Serve.HostileClients Serve.Security Serve.CrossSiteInChromium
  Serve.FaultsWhileSaving PROPERTIES LABELS serve TIMEOUT 900 FIXTURES_REQUIRED small_workspace)

# Review outputs (tests/review/check.py) on the golden run's workspace: every mesh file through
# VTK's readers, the GLB through the Khronos glTF validator, the plan's pixels in the review
# sheets, the review pages in headless Chromium and the Slicer scene.
add_test(NAME Review.PhantomOutputs
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/review/check.py ${CMAKE_BINARY_DIR}/test-tmp/golden/backward/ws)
set_tests_properties(Review.PhantomOutputs PROPERTIES LABELS review TIMEOUT 600 FIXTURES_REQUIRED golden_workspace)

# No function in the stage libraries longer than one screen without a reason written above it.
add_test(NAME Code.FunctionLengths COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/scripts/function-lengths)
set_tests_properties(Code.FunctionLengths PROPERTIES LABELS code)

# A real one-node Slurm cluster (scripts/slurm-local): a job completes, a failing job is
# accounted with its exit code, and the cluster stops clean. The two Slurm tests never overlap (the
# cluster has fixed ports and one folder); other tests run beside them.
add_test(NAME Slurm.LocalCluster
  COMMAND ${PROJECT_SOURCE_DIR}/tests/slurm/check.sh ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
          ${CMAKE_BINARY_DIR}/test-tmp/slurm)
set_tests_properties(Slurm.LocalCluster PROPERTIES LABELS slurm TIMEOUT 300 RESOURCE_LOCK slurm_cluster SKIP_RETURN_CODE 77)

# A small cohort through the real Snakemake workflow (tests/cohort/check.py): two phantom scans x
# two robot variants, the atlas, the report, a rerun that does nothing, and a run killed midway
# whose rerun keeps the finished shards. With --slurm, the same through scripts/slurm-local.
add_test(NAME Cohort.LocalAndKilled
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/cohort/check.py --bin ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
          --work ${CMAKE_BINARY_DIR}/test-tmp/cohort)
set_tests_properties(Cohort.LocalAndKilled PROPERTIES LABELS cohort TIMEOUT 900 SKIP_RETURN_CODE 77)
add_test(NAME Slurm.Cohort
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/cohort/check.py --bin ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
          --work ${CMAKE_BINARY_DIR}/test-tmp/cohort-slurm --slurm)
set_tests_properties(Slurm.Cohort PROPERTIES LABELS "slurm;cohort" TIMEOUT 1500 RESOURCE_LOCK slurm_cluster SKIP_RETURN_CODE 77)
