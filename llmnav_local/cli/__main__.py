from llmnav_local.cli.app import main

main()
