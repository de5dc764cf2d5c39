"""The PDF reports: identification, plan and study, on one shared layout."""
