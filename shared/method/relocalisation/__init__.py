"""Relocalisation of a robot whose place is unknown (DESIGN §8, issue 10).

====================  ====================================================================
module                what
====================  ====================================================================
``vocabulary``        the map's bag of PGH words: k-means over its model lines; cache files
``shortlist``         tf-idf ranking of every model, nodes by voting over the turn's views
``relocalise``        turn and capture, shortlist, confirm with the full recognition, the
                      answer (or lost: probe or step towards the hint and look again)
``approach``          onto the node named (a node not reached: look again from there),
                      and the probe of a lost robot
``index``             the index of a map built once and cached under its fingerprint
====================  ====================================================================
"""

from shared.method.relocalisation.approach import approach, reach_named_node, servo_probe
from shared.method.relocalisation.index import load_or_build_index
from shared.method.relocalisation.relocalise import (
    Candidate,
    ConfirmJob,
    InProcessConfirmer,
    Localisation,
    RelocalisationParams,
    TurnViews,
    capture_turn,
    confirm_jobs,
    decide,
    locate,
    relocalise,
    shortlist,
)
from shared.method.relocalisation.shortlist import ModelIndex, build_index
from shared.method.relocalisation.vocabulary import VocabularyParams

__all__ = [
    "Candidate",
    "ConfirmJob",
    "InProcessConfirmer",
    "Localisation",
    "ModelIndex",
    "RelocalisationParams",
    "TurnViews",
    "VocabularyParams",
    "approach",
    "build_index",
    "capture_turn",
    "confirm_jobs",
    "decide",
    "load_or_build_index",
    "locate",
    "reach_named_node",
    "relocalise",
    "servo_probe",
    "shortlist",
]
