"""Old import path of the disk models' builder, kept for code written against it. The model lives
in drumsim/models/disks/."""

from .models.disks.build import (AREA_FACTOR, COMPOUND_BODIES, build_disks, disk_wall_geometry,  # noqa: F401
                                 n_disk_grains)
