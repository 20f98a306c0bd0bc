"""Laser-scanner people tracker (the paper's Section VI-A): background model, VB Gaussian
mixture features, JPDAF / SJPDAF tracks, a Bayes filter on the number of persons, and the
person closest to the robot."""

from itascc.tracker.background import BackgroundModel
from itascc.tracker.tracker import Feature, PeopleTracker, Track, TrackerConfig

__all__ = ["BackgroundModel", "Feature", "PeopleTracker", "Track", "TrackerConfig"]
