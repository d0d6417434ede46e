"""The relocalisation index of a map, built once and cached under the map's fingerprint
(DESIGN §8: the vocabulary is ~8 s once per map). The cache file is named by the map's
fingerprint and a digest of every setting that shapes it, and written atomically (the cache
directory is shared by every process of the machine)."""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from pathlib import Path

from shared.method.camera import StereoRig
from shared.method.recognition import PGHParams
from shared.method.relocalisation.shortlist import (
    DEFAULT_SCALES,
    ModelIndex,
    ModelSegments,
    build_index,
)
from shared.method.relocalisation.vocabulary import (
    VocabularyParams,
    index_path,
    load_arrays,
    params_digest,
    save_arrays,
)
from shared.method.topomap import TopologicalMap

log = logging.getLogger(__name__)


def load_or_build_index(
    tmap: TopologicalMap, segments: ModelSegments, map_fingerprint: str,
    cache_dir: Path | None, *, rig: StereoRig | None = None, pgh: PGHParams | None = None,
    params: VocabularyParams | None = None, scales: Sequence[float] = DEFAULT_SCALES,
) -> ModelIndex:
    """The cached index of the map named `map_fingerprint`, or a new one (then cached;
    `cache_dir` None: not cached). A cache file that does not match the map is rebuilt."""
    rig, pgh, params = rig or StereoRig(), pgh or PGHParams(), params or VocabularyParams()
    path = None
    if cache_dir is not None:
        path = index_path(cache_dir, map_fingerprint,
                          params_digest(rig, pgh, params, [float(s) for s in scales]))
        arrays = load_arrays(path)
        if arrays is not None:
            try:
                index = ModelIndex.from_arrays(arrays)
                if len(index.node_ids) == sum(len(n.models) for n in tmap.nodes):
                    return index
                log.warning("relocalisation cache %s is of another map: rebuilding", path)
            except (KeyError, ValueError, TypeError) as e:
                log.warning("relocalisation cache %s unusable (%s): rebuilding", path, e)
    t0 = time.perf_counter()
    index = build_index(tmap, segments, rig=rig, pgh=pgh, params=params, scales=scales)
    log.info("relocalisation index of map %s: %d models, %d words in %.1f s", map_fingerprint,
             len(index.node_ids), index.n_words, time.perf_counter() - t0)
    if path is not None:
        save_arrays(path, index.arrays())
    return index
