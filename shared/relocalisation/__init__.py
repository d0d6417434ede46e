"""Relocalisation of a robot whose place is unknown (DESIGN §8, issue 10).

====================  ====================================================================
module                what
====================  ====================================================================
``vocabulary``        the map's bag of PGH words: k-means over its model lines; cache files
``shortlist``         tf-idf ranking of every model, nodes by voting over the turn's views
``relocalise``        turn and capture, shortlist, confirm with the full recognition, the
                      answer (or lost: step towards the hint and look again) and the
                      approach onto the node
``index``             the index of a map built once and cached under its fingerprint
====================  ====================================================================
"""

from shared.relocalisation.index import load_or_build_index
from shared.relocalisation.relocalise import (
    Candidate,
    ConfirmJob,
    InProcessConfirmer,
    Localisation,
    RelocalisationParams,
    TurnViews,
    approach,
    capture_turn,
    confirm_jobs,
    decide,
    locate,
    relocalise,
    servo_probe,
    shortlist,
)
from shared.relocalisation.shortlist import ModelIndex, build_index
from shared.relocalisation.vocabulary import VocabularyParams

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
    "relocalise",
    "servo_probe",
    "shortlist",
]
