from msmatool.cli import app

if __name__ == "__main__":  # a worker process re-imports this module and must not run the CLI
    app(prog_name="msmatool")
