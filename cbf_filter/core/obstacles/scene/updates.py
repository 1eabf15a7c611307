"""Obstacle updates -> a :class:`Scene`: the one path by which the node and the
bag replays apply ``visualization_msgs/MarkerArray`` updates (no ROS import;
``cbf_filter.nodes.markers.marker_updates`` turns the message into the plain
:class:`MarkerUpdate` values used here).

The obstacle set is the scene_file's (static) obstacles plus the live markers,
keyed ``ns/id``. One array is applied as a whole or refused as a whole:

* refused as a whole, the obstacles unchanged, if afterwards more than
  ``max_obstacles`` obstacles (static + live + refused markers) would be known
  (decided on the keys alone, before any marker is converted), or if the array
  has more than ``2 max_obstacles + 1`` markers (:func:`too_many_markers`: no
  valid update needs more than ``max_obstacles`` deletes, one DELETEALL and
  ``max_obstacles`` adds);
* otherwise each marker is applied in order; a marker that does not convert is
  refused alone (its key and reason kept in :attr:`ObstacleSet.refused`) and the
  others still apply. DELETE and DELETEALL never remove a static obstacle.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, Iterable, Sequence

from .errors import SceneError
from .model import Obstacle, Scene


@dataclass(frozen=True)
class MarkerUpdate:
    """What one marker asks for, as plain values.

    ``action`` is ``'add'``, ``'delete'`` or ``'clear'``; ``key`` is ``ns/id``
    for 'add' and 'delete', the namespace for 'clear' (``''`` = every live
    marker). For 'add', ``build()`` returns the :class:`Obstacle` or raises
    (the marker is then refused with the error's text); it is called only
    once the array has passed the ``max_obstacles`` check."""

    action: str
    key: str
    build: Callable[[], Obstacle] | None = None


@dataclass
class ObstacleSet:
    """The obstacles filtered with: ``obstacles`` by name (the static ones
    first, then live markers by ``ns/id``, in insertion order), ``live`` the
    marker keys among them, ``refused`` marker keys -> reason."""

    obstacles: dict[str, Obstacle]
    live: set[str] = field(default_factory=set)
    refused: dict[str, str] = field(default_factory=dict)

    @classmethod
    def of(cls, scene: Scene) -> "ObstacleSet":
        """A scene's obstacles, all static."""
        return cls({o.name: o for o in scene.obstacles})


def too_many_markers(count: int | None, max_obstacles: int) -> bool:
    """True if an array of ``count`` markers cannot be a valid update
    (``count > 2 max_obstacles + 1``); False for an unknown count (None)."""
    return count is not None and count > 2 * max_obstacles + 1


def _cleared(keys: Iterable[str], ns: str) -> list[str]:
    return [k for k in keys if not ns or k.rsplit('/', 1)[0] == ns]


def _count_after(updates: Sequence[MarkerUpdate], known: set[str]) -> set[str]:
    """The marker keys known after ``updates`` (live or refused)."""
    keys = set(known)
    for up in updates:
        if up.action == 'clear':
            keys.difference_update(_cleared(keys, up.key))
        elif up.action == 'delete':
            keys.discard(up.key)
        else:
            keys.add(up.key)
    return keys


def apply_updates(updates: Sequence[MarkerUpdate], ms: ObstacleSet,
                  max_obstacles: int) -> tuple[ObstacleSet, list[str]]:
    """A new :class:`ObstacleSet` after one array (``ms`` is not changed) and
    the keys of the markers refused in it. O(markers + obstacles).

    Raises:
        SceneError: the whole array refused, if afterwards more than
            ``max_obstacles`` obstacles would be known.
    """
    static = len(ms.obstacles) - len(ms.live)
    keys = _count_after(updates, ms.live | ms.refused.keys())
    if static + len(keys) > max_obstacles:
        raise SceneError(f'obstacles: a MarkerArray of {len(updates)} markers would make '
                         f'{static + len(keys)} obstacles, more than max_obstacles '
                         f'{max_obstacles}; refused as a whole (the obstacles stay as they were)')
    new = ObstacleSet(dict(ms.obstacles), set(ms.live), dict(ms.refused))
    refused = []
    for up in updates:
        if up.action == 'add':
            try:
                assert up.build is not None, f"marker '{up.key}': 'add' without build"
                new.obstacles[up.key] = up.build()
            except Exception as exc:  # never crash on input
                new.refused[up.key] = str(exc)
                refused.append(up.key)
                continue
            new.live.add(up.key)
            new.refused.pop(up.key, None)
            continue
        gone = [up.key] if up.action == 'delete' else _cleared(new.live | new.refused.keys(),
                                                               up.key)
        for k in gone:  # DELETEALL leaves the static obstacles alone
            if k in new.live:
                del new.obstacles[k]
            new.live.discard(k)
            new.refused.pop(k, None)
    return new, refused


class SceneUpdater:
    """A scene and its :class:`ObstacleSet`, updated one array at a time
    (each applied array is one new scene, ``version + 1``)."""

    def __init__(self, scene: Scene, max_obstacles: int) -> None:
        self.scene = scene
        self.obstacles = ObstacleSet.of(scene)
        self.max_obstacles = max_obstacles

    def apply(self, updates: Sequence[MarkerUpdate]) -> list[str]:
        """Apply one array; the keys of the markers refused in it.

        Raises:
            SceneError: the whole array refused (nothing changed).
        """
        new, refused = apply_updates(updates, self.obstacles, self.max_obstacles)
        self.obstacles = new  # one scene rebuild per array, not per marker
        self.scene = dataclasses.replace(self.scene, obstacles=list(new.obstacles.values()),
                                         version=self.scene.version + 1)
        return refused
