"""Where a campaign's scenes come from (``furniture-eval --scenes``): a generated family or a directory.

- ``paper``: the authors' sampling (:class:`~furniture_sim.generator.PaperGeneratorConfig`), the
  distribution on which our numbers compare with the paper's;
- ``ours``: our sparser generator (:class:`~furniture_sim.generator.GeneratorConfig`), a separate,
  easier result;
- ``rooms``: beds between walls (:class:`~furniture_sim.rooms.RoomsConfig`): corridors, doors and
  wards, the kind and the size of a scene set by its index (``--agents`` does not apply);
- a directory: every ``*.yaml`` / ``*.yml`` scenario file in it (any N, any footprint kinds; the
  file's own ``law`` is ignored, the campaign runs each law it is asked for). The
  files are read and validated once, in the parent; their content travels with the settings, so a
  worker on another machine needs no access to them.

A scene is addressed as ``(source, n_agents, index)``: a generated scene is a pure function of
``(family, seed, n_agents, index)``; a directory's scene ``index`` is its ``index``-th file in
sorted order (and ``n_agents`` its number of agents). Scenes with walls or uncontrolled agents
(directories, ``rooms``) are asked, law by law, whether the law can run them
(:attr:`~furniture_sim.evaluation.laws.Contender.unsupported`).
"""

from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Iterator, Mapping, Optional

from furniture_dsm.errors import ConfigError, read_yaml

from ..generator import FAMILIES, SceneConfig, random_scenario, scene_config
from furniture_dsm.scenario import Scenario, scenario_from_dict, scenario_to_dict

__all__ = ["SceneSource", "GeneratedScenes", "DirectoryScenes", "SceneFileErrors", "parse_scenes", "DEFAULT_SCENES",
           "scenario_of", "SCENE_SUFFIXES"]

#: The scenes of ``furniture-eval`` without ``--scenes``: the paper's distribution (see the CLI's help).
DEFAULT_SCENES = "paper"
#: File name endings read from a scene directory.
SCENE_SUFFIXES = (".yaml", ".yml")
#: Scenes kept per worker process (a scene is run by every law in a row: generated once).
_CACHE_SIZE = 64


class SceneSource(ABC):
    """A set of scenes with a name (the ``scenes`` column of results.csv)."""

    name: str

    @abstractmethod
    def keys(self, agents, scenarios: int) -> Iterator[tuple[int, int]]:
        """The scenes of a campaign as ``(n_agents, index)``, given ``--agents`` and ``--scenarios``."""

    @abstractmethod
    def scenario(self, seed: int, n_agents: int, index: int) -> Scenario:
        """Scene ``index`` of size ``n_agents`` (under campaign seed ``seed``)."""

    #: Every scene is beds only, all controlled, no walls (no law needs to be asked whether it runs them).
    plain: bool = False

    def scene_file(self, index: int) -> str:
        """The file a scene comes from ('' for generated ones)."""
        return ""

    def scene_kind(self, index: int) -> str:
        """The kind of scene ``index`` within its source (``corridor``, ``door``, ``ward`` of ``rooms``; '')."""
        return ""

    @abstractmethod
    def fingerprint(self) -> dict:
        """What decides this source's scenes, JSON-ready (campaign.json; a resume must match it)."""

    @abstractmethod
    def describe(self) -> str:
        """One line for reports."""


@dataclass(frozen=True)
class GeneratedScenes(SceneSource):
    """Scenes drawn by a scene family of :mod:`furniture_sim.generator`."""

    config: SceneConfig

    @property
    def name(self) -> str:
        return self.config.family

    @property
    def plain(self) -> bool:
        return self.config.plain

    def keys(self, agents, scenarios: int) -> Iterator[tuple[int, int]]:
        return self.config.keys(agents, scenarios)

    def scenario(self, seed: int, n_agents: int, index: int) -> Scenario:
        return random_scenario(seed, n_agents, index, self.config, law="safe-hdsm")

    def scene_kind(self, index: int) -> str:
        return self.config.kind(index)

    def fingerprint(self) -> dict:
        return {"family": self.config.family, **asdict(self.config)}

    def describe(self) -> str:
        return self.config.describe()


class SceneFileErrors(Exception):
    """Bad scenario files of a scene directory: one :class:`ConfigError` per file (:attr:`errors`)."""

    def __init__(self, errors: list[ConfigError]):
        super().__init__("\n".join(str(e) for e in errors))
        self.errors = errors


@dataclass(frozen=True, eq=False)
class DirectoryScenes(SceneSource):
    """The scenario files of a directory, validated (see the module).

    Attributes
    ----------
    name : the directory's name (results.csv's ``scenes``). root : the directory as given.
    files : file names, sorted. data : each file's validated scenario as a mapping (the YAML schema).
    digests : SHA-256 of each file's bytes (the fingerprint: a changed file is another campaign).
    """

    name: str
    root: str
    files: tuple[str, ...]
    data: tuple[Mapping, ...] = field(repr=False)
    digests: tuple[str, ...] = field(repr=False)

    @classmethod
    def load(cls, path) -> "DirectoryScenes":
        """Read and validate every scenario file of directory ``path``.

        Raises
        ------
        ConfigError
            Not a directory, or no scenario file in it.
        SceneFileErrors
            Some files are bad: one one-line error for each.
        """
        root = Path(path)
        if not root.is_dir():
            raise ConfigError("--scenes", "", f"{path}: not a scene family ({', '.join(FAMILIES)}) nor a directory")
        files = sorted(p for p in root.iterdir() if p.is_file() and p.suffix.lower() in SCENE_SUFFIXES)
        if not files:
            raise ConfigError("--scenes", "", f"{path}: no scenario files ({', '.join(SCENE_SUFFIXES)}) in it")
        errors, data, digests = [], [], []
        for f in files:
            try:
                raw = f.read_bytes()
                scenario = scenario_from_dict(read_yaml(f, str(f)), str(f))
            except ConfigError as exc:
                errors.append(exc)
                continue
            except OSError as exc:
                errors.append(ConfigError(str(f), "", f"cannot read file ({exc.strerror or exc})"))
                continue
            except UnicodeDecodeError:
                errors.append(ConfigError(str(f), "", "not a text file (invalid UTF-8)"))
                continue
            data.append(scenario_to_dict(scenario))
            digests.append(hashlib.sha256(raw).hexdigest()[:16])
        if errors:
            raise SceneFileErrors(errors)
        name = root.resolve().name or "scenes"
        return cls(name=name, root=str(path), files=tuple(f.name for f in files), data=tuple(data),
                   digests=tuple(digests))

    def size(self, index: int) -> int:
        """Number of agents of scene ``index``."""
        return len(self.data[index]["agents"])

    def keys(self, agents, scenarios: int) -> Iterator[tuple[int, int]]:
        return ((self.size(i), i) for i in range(len(self.files)))

    def scenario(self, seed: int, n_agents: int, index: int) -> Scenario:
        return scenario_from_dict(self.data[index], f"{self.root}/{self.files[index]}")

    def scene_file(self, index: int) -> str:
        return self.files[index]

    def fingerprint(self) -> dict:
        return {"directory": self.name, "files": dict(zip(self.files, self.digests))}

    def describe(self) -> str:
        sizes = sorted({self.size(i) for i in range(len(self.files))})
        return f"{self.name}: {len(self.files)} scenario files from {self.root} (N = {', '.join(map(str, sizes))})"


def parse_scenes(spec: str) -> tuple[SceneSource, ...]:
    """``--scenes``: comma-separated family names (``paper``, ``ours``, ``rooms``) or directories, in that order.

    A name is a family first. A directory's scenes are named after it (its last path component),
    so two directories of one name, or one named like a family, are refused.

    Raises
    ------
    ConfigError
        Empty item, unknown family that is no directory, repeated or clashing names.
    SceneFileErrors
        A directory holds bad scenario files.
    """
    sources: list[SceneSource] = []
    for item in (s.strip() for s in str(spec).split(",")):
        if not item:
            raise ConfigError("--scenes", "", f"empty item in {spec!r}")
        source = GeneratedScenes(scene_config(item)) if item in FAMILIES else DirectoryScenes.load(item)
        clash: Optional[str] = next((s.name for s in sources if s.name == source.name), None)
        if clash is not None or (isinstance(source, DirectoryScenes) and source.name in FAMILIES):
            raise ConfigError("--scenes", "", f"{item}: the scenes name {source.name!r} is taken "
                                              "(use each family once; rename a directory that clashes)")
        sources.append(source)
    return tuple(sources)


@lru_cache(maxsize=_CACHE_SIZE)
def _cached(source: SceneSource, seed: int, n_agents: int, index: int) -> Scenario:
    return source.scenario(seed, n_agents, index)


def scenario_of(source: SceneSource, seed: int, n_agents: int, index: int) -> Scenario:
    """:meth:`SceneSource.scenario`, remembered for the next laws on the same scene (per process)."""
    return _cached(source, seed, n_agents, index)
