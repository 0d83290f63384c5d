"""Print the README's table of every bounded scenario number, from the configs themselves."""

from sim.scenario.parse import range_rows


def main() -> None:
    print("| key | range | why |\n| --- | --- | --- |")
    for key, interval, why in range_rows():
        print(f"| `{key}` | {interval} | {why} |")


if __name__ == "__main__":
    main()
