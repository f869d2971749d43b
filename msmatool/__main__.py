from msmatool.cli import run

if __name__ == "__main__":  # a worker process re-imports this module and must not run the CLI
    run()
