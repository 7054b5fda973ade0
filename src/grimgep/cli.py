"""The ``grimgep`` command line: one entry point, subcommands."""

from __future__ import annotations

import tyro

from grimgep import rollout


def main() -> None:
    tyro.extras.subcommand_cli_from_dict(
        {
            "rollout": rollout.main,
        },
        description="grimgep: robust goal exploration for visual deep RL.",
    )


if __name__ == "__main__":
    main()
