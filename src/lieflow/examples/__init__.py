"""The seed's examples as runnable problems (``python -m lieflow.examples.NAME``)."""
