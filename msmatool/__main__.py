from msmatool.cli import app

app(prog_name="msmatool")
