"""A lab's marker-set file from the command line (``python -m pipeline.markerset``).

``check`` (:mod:`pipeline.markerset.check`) is a dry run of the recorded-data
import: what a folder's files are under a marker-set file, which markers each
holds and how often they are seen, the lab-axis check and the selection, with
the import's own error where it would stop. ``template``
(:mod:`pipeline.markerset.template`) writes a marker-set file's skeleton from
one recording's labels. Both read files and write nothing but their reports;
the schema itself is :mod:`pipeline.core.markers.markerset`.
"""
