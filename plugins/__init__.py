"""meshmark's built-in stages. Each subpackage holds plain functions on arrays and a thin
``stages`` module that wraps them with :func:`flow.stage`; this module registers them all
through the same hook third-party plugins use."""
