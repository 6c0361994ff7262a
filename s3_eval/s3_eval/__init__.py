"""The evaluation runner behind ``./s3 eval`` (issue 15).

A tool package, not a node: it composes the generator, retargeter and verifier libraries
in-process (or the verifier pool of a running graph with ``--graph``). It may import the core
``s3`` and the stage packages; no node package and not the core import it (tests/test_layering.py).
"""
