"""Regenerate models/assets/tag36h11_<id>.png, the plate texture robot.xml loads when compiled on its own."""

import argparse

from sim.camera.tag import TagConfig, write_tag_png
from sim.world.robot import MODELS_DIR


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--id", type=int, default=TagConfig().id)
    args = parser.parse_args()
    path = MODELS_DIR / "assets" / f"tag36h11_{args.id}.png"
    write_tag_png(TagConfig(id=args.id), path)
    print(path)


if __name__ == "__main__":
    main()
