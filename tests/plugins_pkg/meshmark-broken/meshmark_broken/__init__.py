"""Deliberately broken: importing it fails, as a plugin with a missing dependency would."""

import meshmark_dependency_that_does_not_exist  # noqa: F401
