"""The research harness beside the console's model: the paper's evaluation protocol
and report, the benchmark against stock GPyTorch, and the baselines only they use.

    python -m models.research.evaluate --out DIR [--quick] [--jobs N]
    python -m models.research.bench --json

Needs the ``research`` extra (``pip install -e '.[research]'``: matplotlib,
scikit-learn, tqdm). Nothing in ``app``, ``sim`` or ``db`` and nothing else in
``models`` imports it (``[tool.importlinter]`` in pyproject.toml).

Modules: :mod:`~models.research.experiments` (the protocol as plain functions),
:mod:`~models.research.search` (methods and their grids),
:mod:`~models.research.evaluate` (Fig. 5 and 6, ``report.md``),
:mod:`~models.research.report` and :mod:`~models.research.figures` (its writing),
:mod:`~models.research.bench` and :mod:`~models.research.reference` (the
benchmark and the stock GPyTorch model it is measured against),
:mod:`~models.research.naive` (scene mean, population prior) and
:mod:`~models.research.neural` (the MLP-ensemble baseline).
"""
