#!/bin/sh
# A ';' in a TEST_CASE name splits it into two ctest entries (a CMake list) whose filters match
# no test, and Catch2 passes a run that matched nothing: those tests would never run. Fails naming them.
found=$(grep -rnE 'TEST_CASE\("[^"]*;' "$1" --include='*.cpp')
if [ -n "$found" ]; then
  echo "TEST_CASE names with a ';' (ctest would split them and run nothing):"
  echo "$found"
  exit 1
fi
echo "no TEST_CASE name holds a ';'"
