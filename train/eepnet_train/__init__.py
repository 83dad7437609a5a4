"""EEPNet-rs training: the two-branch feature extractor, the matching layer, the losses.

Reads the shards `eepnet dataset` writes; never re-implements a preprocessing stage.
"""
