"""The project's import layout (issue #48): the installed package never reaches into experiments/ or
benchmarks/, and no module imports itself back through others, at module level or inside a function."""

from __future__ import annotations

import ast
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = ("focops_jax", "envs_mjx")             # what `pip install` makes importable on its own
SCRIPTS = ("experiments", "benchmarks")           # may import the package, never the other way
PROJECT = PACKAGE + SCRIPTS


def _modules() -> dict[str, str]:
  """Dotted name -> path of every .py file of the project's top-level packages."""
  found = {}
  for top in PROJECT:
    for folder, _, files in os.walk(os.path.join(ROOT, top)):
      for name in files:
        if name.endswith(".py"):
          parts = os.path.relpath(os.path.join(folder, name), ROOT)[:-len(".py")].split(os.sep)
          found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = os.path.join(folder, name)
  return found


def _imported(module: str, path: str) -> list[tuple[str, int]]:
  """(dotted name, line) of every import in the file, wherever it stands; relative ones made absolute.
  `from pkg import name` gives pkg.name: the submodule if there is one, else (resolved) pkg itself."""
  package = module if path.endswith("__init__.py") else module.rpartition(".")[0]
  with open(path) as f:
    tree = ast.parse(f.read(), path)
  names = []
  for node in ast.walk(tree):
    if isinstance(node, ast.Import):
      names += [(alias.name, node.lineno) for alias in node.names]
    elif isinstance(node, ast.ImportFrom):
      base = node.module or ""
      if node.level:
        anchor = package.split(".")[:len(package.split(".")) - (node.level - 1)]
        base = ".".join(anchor + ([base] if base else []))
      names += [(f"{base}.{alias.name}" if base else alias.name, node.lineno) for alias in node.names]
  return names


def _resolve(name: str, modules: dict[str, str]) -> str | None:
  """The project module an imported name lives in: the longest dotted prefix that is a module."""
  parts = name.split(".")
  for end in range(len(parts), 0, -1):
    if ".".join(parts[:end]) in modules:
      return ".".join(parts[:end])
  return None


def _graph() -> dict[str, set[str]]:
  modules = _modules()
  graph = {}
  for module, path in modules.items():
    targets = {_resolve(name, modules) for name, _ in _imported(module, path)}
    graph[module] = {t for t in targets if t is not None and t != module}
  return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
  """One cycle (as a path that returns to its start) per strongly connected component of several modules."""
  index, low, stack, on_stack, components = {}, {}, [], set(), []

  def visit(node: str) -> None:  # Tarjan's algorithm
    index[node] = low[node] = len(index)
    stack.append(node)
    on_stack.add(node)
    for target in sorted(graph[node]):
      if target not in index:
        visit(target)
        low[node] = min(low[node], low[target])
      elif target in on_stack:
        low[node] = min(low[node], index[target])
    if low[node] == index[node]:
      component = set()
      while True:
        member = stack.pop()
        on_stack.discard(member)
        component.add(member)
        if member == node:
          break
      if len(component) > 1:
        components.append(component)

  for node in sorted(graph):
    if node not in index:
      visit(node)
  return [_path_within(graph, component) for component in components]


def _path_within(graph: dict[str, set[str]], component: set[str]) -> list[str]:
  start = min(component)
  parents, frontier = {start: None}, [start]
  while frontier:  # breadth first from start, inside the component, until an edge returns to start
    following = []
    for node in frontier:
      for target in sorted(graph[node] & component):
        if target == start:
          path = [node]
          while parents[path[-1]] is not None:
            path.append(parents[path[-1]])
          return path[::-1] + [start]
        if target not in parents:
          parents[target] = node
          following.append(target)
    frontier = following
  raise AssertionError(f"{sorted(component)} is not strongly connected")


def test_the_package_imports_nothing_from_experiments_or_benchmarks():
  modules = _modules()
  offending = [f"{os.path.relpath(path, ROOT)}:{line} imports {name}"
               for module, path in sorted(modules.items()) if module.split(".")[0] in PACKAGE
               for name, line in sorted(_imported(module, path), key=lambda n: n[1])
               if name.split(".")[0] in SCRIPTS]
  assert not offending, "\n".join(offending)


def test_no_import_cycle_among_the_projects_modules():
  graph = _graph()
  assert {"focops_jax.cli", "envs_mjx.tasks.hopper", "experiments.paper", "benchmarks.envs"} <= set(graph)
  cycles = _cycles(graph)
  assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(cycle) for cycle in cycles)


def test_the_cycle_finder_finds_a_cycle():
  graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
  assert _cycles(graph) == [["a", "b", "c", "a"]]
  assert _cycles({"a": {"b"}, "b": set()}) == []
