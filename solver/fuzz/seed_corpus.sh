#!/usr/bin/env bash
# Seed the fuzz corpora with the real inputs: the shipped case files, the mesh fixtures, an STL.
set -euo pipefail
cd "$(dirname "$0")"
root=../..
mkdir -p corpus/case_parser corpus/msh corpus/vtu corpus/stl
for c in "$root"/cases/*/case.toml; do cp "$c" "corpus/case_parser/$(basename "$(dirname "$c")").toml"; done
cp "$root"/solver/tests/data/*.msh corpus/msh/
cp "$root"/solver/tests/data/*.vtu corpus/vtu/
# A small VTU written by the solver itself (tled mesh), and a closed ASCII STL (a tetrahedron).
if [ -x "$root/target/release/tled" ]; then
  tmp=$(mktemp -d)
  "$root/target/release/tled" mesh "$root/cases/column/case.toml" --out "$tmp/column.vtu" >/dev/null 2>&1 && cp "$tmp/column.vtu" corpus/vtu/
  rm -rf "$tmp"
fi
cat > corpus/stl/tet.stl <<'STL'
solid tet
facet normal 0 0 -1
 outer loop
  vertex 0 0 0
  vertex 0 1 0
  vertex 1 0 0
 endloop
endfacet
facet normal 0 -1 0
 outer loop
  vertex 0 0 0
  vertex 1 0 0
  vertex 0 0 1
 endloop
endfacet
facet normal -1 0 0
 outer loop
  vertex 0 0 0
  vertex 0 0 1
  vertex 0 1 0
 endloop
endfacet
facet normal 0.577 0.577 0.577
 outer loop
  vertex 1 0 0
  vertex 0 1 0
  vertex 0 0 1
 endloop
endfacet
endsolid tet
STL
echo "seeded: $(ls corpus/case_parser | wc -l) case files, $(ls corpus/msh | wc -l) msh, $(ls corpus/vtu | wc -l) vtu, $(ls corpus/stl | wc -l) stl"
