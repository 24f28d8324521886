from gspnr_cli.cli import main

main()
