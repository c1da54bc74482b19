"""glaredet's lab: the research beside the product, importing :mod:`glaredet`.

Cross-validation (:mod:`lab.experiments`), nested selection of the decision
(:mod:`lab.selection`), reports (:mod:`lab.report`, :mod:`lab.bysize`), paired comparisons
(:mod:`lab.compare`), glare-free checks (:mod:`lab.glarefree`), the studies
(:mod:`lab.studies`) and the recipes that are not shipped (``lab/recipes/*.json``). Run it
from the repository root: ``python -m lab --help``. It is not part of the wheel.
"""
